"""Bad result files and bad options of `plot`, `export` and `evaluate`: one clear line naming the
file, the field and what was expected, never a traceback, a Python repr or a silent picture."""

from __future__ import annotations

import json
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from fieldsdk import Pipeline
from fieldsdk.cli import cli
from fieldsdk.core.errors import InputError
from fieldsdk.io.videojson import write_video_json
from fieldsdk.result import read_result
from fieldsdk.synth.toy import toy_sequence

import cli_errors

T, N = 6, 3


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> tuple[Path, Path]:
    """A toy clip (video.json with ground truth) and its result .npz."""
    d = tmp_path_factory.mktemp("clip")
    seq = toy_sequence(frames=T, players=N, seed=0, name="clip")
    video = write_video_json(seq, d / "clip.video.json")
    poses = Pipeline(initializer="ray-ground", refiner="none").run(seq).save(d / "p.npz")
    return video, poses


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


#: Python reprs an error line must not hold
REPRS = ("slice(", "np.float", "np.int", "Traceback")
one_line_error = partial(cli_errors.one_line_error, forbidden=REPRS)


def rewrite(src: Path, dst: Path, meta_update: dict | None = None, raw_metadata: str | None = None,
            **arrays) -> Path:
    """A copy of the result ``src`` with some arrays (or its metadata) replaced."""
    with np.load(src, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(str(data["metadata"]))
    meta.update(meta_update or {})
    data["metadata"] = np.array(raw_metadata if raw_metadata is not None else json.dumps(meta))
    data.update(arrays)
    np.savez(dst, **data)
    return dst


def _z(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# -- 1. kloppy --coordinates -------------------------------------------------------------------
def test_unknown_kloppy_coordinate_system(runner, clip, tmp_path):
    pytest.importorskip("kloppy")
    _, poses = clip
    line = one_line_error(runner.invoke(cli, ["export", str(poses), "-f", "kloppy", "--coordinates", "nosuch",
                                              "-o", str(tmp_path / "k.csv")]),
                          "--coordinates", "'nosuch'", "tracab", "secondspectrum", "kloppy", code=2)
    assert "NOSUCH" not in line and not (tmp_path / "k.csv").exists()
    with pytest.raises(InputError, match="unknown coordinate system 'nosuch'; expected one of .*tracab") as info:
        read_result(poses).to_kloppy(coordinate_system="nosuch")
    assert info.value.field == "coordinate_system"
    ok = runner.invoke(cli, ["export", str(poses), "-f", "kloppy", "--coordinates", "TRACAB",
                             "-o", str(tmp_path / "k.csv")])
    assert ok.exit_code == 0, ok.output


# -- 2. plot --dpi -----------------------------------------------------------------------------
@pytest.mark.parametrize("dpi", ["0", "-5", "100000"])
def test_plot_dpi_out_of_range(runner, clip, tmp_path, dpi):
    _, poses = clip
    one_line_error(runner.invoke(cli, ["plot", str(poses), "--dpi", dpi, "-o", str(tmp_path / "f.png")]),
                   "--dpi", "10<=x<=1200", code=2)
    assert not (tmp_path / "f.png").exists()


def test_save_figure_rejects_bad_dpi(clip, tmp_path):
    pytest.importorskip("matplotlib")
    from fieldsdk import plots
    from fieldsdk.plots._common import new_figure

    fig = new_figure((2, 2))
    with pytest.raises(InputError, match="expected a positive resolution in dots per inch, got 0"):
        plots.save_figure(fig, tmp_path / "f.png", dpi=0)
    with pytest.raises(InputError, match="100000 dpi makes a 200000 x 200000 pixel image"):
        plots.save_figure(fig, tmp_path / "f.png", dpi=100000)
    assert not list(tmp_path.iterdir())


# -- 3. and 6. plot reads .npz files the way export and evaluate do ---------------------------------
def test_plot_truncated_result(runner, clip, tmp_path):
    _, poses = clip
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(poses.read_bytes()[:2000])
    one_line_error(runner.invoke(cli, ["plot", str(trunc), "-o", str(tmp_path / "f.png")]),
                   str(trunc), "not a readable result .npz")


def test_plot_npz_that_is_not_a_result(runner, tmp_path):
    nr = tmp_path / "nr.npz"
    np.savez(nr, x=np.zeros(3))
    line = one_line_error(runner.invoke(cli, ["plot", str(nr), "-o", str(tmp_path / "f.png")]),
                          str(nr), "not a fieldsdk result: missing arrays joints_world")
    assert "pose source" not in line


def test_evaluate_directory_with_a_damaged_result(runner, clip, tmp_path):
    video, poses = clip
    d = tmp_path / "preds"
    d.mkdir()
    (d / "p.npz").write_bytes(poses.read_bytes())
    (d / "broken.npz").write_bytes(poses.read_bytes()[:2000])
    one_line_error(runner.invoke(cli, ["evaluate", str(video), "--pred", str(d), "--n-boot", "10", "-q"]),
                   str(d / "broken.npz"), "not a readable result .npz")


# -- 4. arrays of the wrong shape, type or content ------------------------------------------------
BAD = {
    "ids": (lambda z, m: {"meta_update": {"player_ids": m["player_ids"][:1]}},
            "field 'metadata.player_ids'", f"expected {N} player ids", "found 1"),
    "valid": (lambda z, m: {"valid": z["valid"][:2]},
              "field 'valid'", f"({T}, {N})", f"found (2, {N})"),
    "joints": (lambda z, m: {"joints_world": z["joints_world"][:, :, :17]},
               "field 'joints_world'", "(T, N, 25, 3)", f"found ({T}, {N}, 17, 3)"),
    "root": (lambda z, m: {"root_cam": z["root_cam"][:, :2]},
             "field 'root_cam'", f"({T}, {N}, 3)", f"found ({T}, 2, 3)"),
    "reason": (lambda z, m: {"invalid_reason": z["invalid_reason"][:, :, None]},
               "field 'invalid_reason'", f"({T}, {N})", f"found ({T}, {N}, 1)"),
    "code": (lambda z, m: {"invalid_reason": np.where(np.arange(N) == 2, 77, z["invalid_reason"]).astype(np.uint8)},
             "field 'invalid_reason', frame 0, player 2", "unknown reason code 77"),
    "text": (lambda z, m: {"joints_world": z["joints_world"].astype(str)},
             "field 'joints_world'", "expected floating-point numbers", "found text"),
    "fps": (lambda z, m: {"meta_update": {"fps": "fast"}}, "field 'metadata.fps'", "positive frame rate"),
}


def _bad_file(clip, tmp_path, which) -> tuple[Path, tuple[str, ...]]:
    _, poses = clip
    z = _z(poses)
    make, *needles = BAD[which]
    bad = rewrite(poses, tmp_path / f"bad_{which}.npz", **make(z, json.loads(str(z["metadata"]))))
    return bad, (str(bad), *needles)


@pytest.mark.parametrize("which", sorted(BAD))
def test_inconsistent_result_is_refused_by_the_reader(clip, tmp_path, which):
    bad, needles = _bad_file(clip, tmp_path, which)
    with pytest.raises(InputError) as info:
        read_result(bad)
    for n in needles:
        assert n in str(info.value), str(info.value)
    assert info.value.file == str(bad)


@pytest.mark.parametrize("which", ["ids", "valid", "joints"])
@pytest.mark.parametrize("command", ["export", "plot", "trajectories", "evaluate"])
def test_inconsistent_result_every_command(runner, clip, tmp_path, which, command):
    video, _ = clip
    bad, needles = _bad_file(clip, tmp_path, which)
    out = tmp_path / "out"
    args = {"export": ["export", str(bad), "-f", "csv", "-o", str(out.with_suffix(".csv"))],
            "plot": ["plot", str(bad), "-o", str(out.with_suffix(".png"))],
            "trajectories": ["plot", str(bad), "-k", "trajectories", "-o", str(out.with_suffix(".png"))],
            "evaluate": ["evaluate", str(video), "--pred", str(bad), "--n-boot", "10", "-q"]}[command]
    one_line_error(runner.invoke(cli, args), *needles)
    assert not list(tmp_path.glob("out*"))


def test_result_json_is_checked_too(runner, clip, tmp_path):
    video, poses = clip
    path = read_result(poses).save(tmp_path / "p.json")
    doc = json.loads(path.read_text())
    doc["valid"] = doc["valid"][:2]
    path.write_text(json.dumps(doc))
    one_line_error(runner.invoke(cli, ["evaluate", str(video), "--pred", str(path), "--n-boot", "10", "-q"]),
                   str(path), "field 'valid'", f"found (2, {N})")


# -- 5. metadata -----------------------------------------------------------------------------------
def test_metadata_not_json(runner, clip, tmp_path):
    _, poses = clip
    bad = rewrite(poses, tmp_path / "m.npz", raw_metadata="{bad")
    line = one_line_error(runner.invoke(cli, ["export", str(bad), "-f", "csv", "-o", str(tmp_path / "x.csv")]),
                          str(bad), "field 'metadata'", "not valid JSON", "line 1, column 2")
    assert "JSONDecodeError" not in line
    bad = rewrite(poses, tmp_path / "l.npz", raw_metadata="[1, 2]")
    one_line_error(runner.invoke(cli, ["plot", str(bad), "-o", str(tmp_path / "x.png")]),
                   "field 'metadata'", "expected a JSON object, found a JSON array")


def test_newer_format_version_is_refused(runner, clip, tmp_path):
    from fieldsdk.io.outputs import RESULT_VERSION

    _, poses = clip
    assert _z(poses) and json.loads(str(_z(poses)["metadata"]))["version"] == RESULT_VERSION
    bad = rewrite(poses, tmp_path / "v7.npz", meta_update={"version": RESULT_VERSION + 6})
    for args in (["export", str(bad), "-f", "csv", "-o", str(tmp_path / "x.csv")],
                 ["plot", str(bad), "-o", str(tmp_path / "x.png")]):
        one_line_error(runner.invoke(cli, args), str(bad), "field 'metadata.version'",
                       f"version {RESULT_VERSION + 6} is newer", "upgrade fieldsdk")
    assert not (tmp_path / "x.csv").exists()
    other = rewrite(poses, tmp_path / "other.npz", meta_update={"format": "someone.else"})
    one_line_error(runner.invoke(cli, ["export", str(other), "-f", "csv", "-o", str(tmp_path / "x.csv")]),
                   "field 'metadata.format'", "expected 'fieldsdk.result'")


# -- 7. --frames as written -------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["trajectories", "heatmap"])
def test_empty_frame_range_is_written_as_given(runner, clip, tmp_path, kind):
    _, poses = clip
    one_line_error(runner.invoke(cli, ["plot", str(poses), "--frames", "5:2", "-k", kind,
                                       "-o", str(tmp_path / "f.png")]),
                   "field 'frames'", "frames 5:2 select no frame", "START < STOP")


def test_heatmap_player_out_of_range(runner, clip, tmp_path):
    _, poses = clip
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", "heatmap", "-p", "99",
                                       "-o", str(tmp_path / "f.png")]),
                   "field 'players'", "player index 99 is out of range", f"there are {N} tracks")


# -- 8. an unwritable output names the user's path, not the temporary ----------------------------
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc (no files can be made there)")
@pytest.mark.parametrize("command", ["evaluate", "export", "plot"])
def test_unwritable_output_names_the_users_path(runner, clip, command):
    video, poses = clip
    target = {"evaluate": "/proc/x.json", "export": "/proc/x.csv", "plot": "/proc/x.png"}[command]
    args = {"evaluate": ["evaluate", str(video), "--pred", str(poses), "--n-boot", "10", "-q", "--format", "json",
                         "-o", target],
            "export": ["export", str(poses), "-f", "csv", "-o", target],
            "plot": ["plot", str(poses), "-o", target]}[command]
    line = one_line_error(runner.invoke(cli, args), f"Error: {target}: ")
    assert ".part" not in line


def test_atomic_path_names_the_target_when_no_temporary_can_be_made(tmp_path, monkeypatch):
    import tempfile

    from fieldsdk.io import atomic

    def refuse(prefix, suffix, dir):
        raise PermissionError(13, "Permission denied", str(Path(dir) / f"{prefix}abc{suffix}"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(PermissionError) as info:
        with atomic.atomic_path(tmp_path / "out.json"):
            pass
    assert info.value.filename == str(tmp_path / "out.json")


# -- 9. nothing to evaluate ---------------------------------------------------------------------------
def test_evaluate_without_any_ground_truth(runner, tmp_path):
    seq = toy_sequence(frames=4, players=2, seed=0, name="nogt")
    seq = seq.model_copy(update={"joints_world_gt": np.full_like(seq.joints_world_gt, np.nan)})
    video = write_video_json(seq, tmp_path / "nogt.video.json")
    poses = Pipeline(initializer="ray-ground", refiner="none").run(seq).save(tmp_path / "nogt.npz")
    line = one_line_error(runner.invoke(cli, ["evaluate", str(video), "--pred", str(poses), "--n-boot", "10", "-q"]),
                          str(video), "field 'joints_world_gt'", "no player-frame has ground truth", "nogt")
    assert "nan %" not in line


# -- 10. --reference ---------------------------------------------------------------------------------
def test_unknown_reference_label(runner, clip, tmp_path):
    video, poses = clip
    one_line_error(runner.invoke(cli, ["evaluate", str(video), "--pred", str(poses), "--reference", "nosuch",
                                       "--breakdowns", str(tmp_path / "bd"), "-q"]),
                   "--reference", "'nosuch'", f"expected one of {poses}", code=2)
    one_line_error(runner.invoke(cli, ["evaluate", str(video), "--pred", str(poses), "--reference", str(poses),
                                       "-q"]),
                   "--reference", "--breakdowns", code=2)
    assert not (tmp_path / "bd").exists()
