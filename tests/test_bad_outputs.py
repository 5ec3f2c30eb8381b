"""Garbage in result files, duplicate inputs, output names that do not fit the format, damaged weights,
and the messages of `export`, `plot`, `evaluate`, `install-weights` and the Python API: one clear line
naming the file, the field, the frame or player and what was expected."""

from __future__ import annotations

import json
import pickle
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from fieldsdk import Pipeline
from fieldsdk.cli import cli
from fieldsdk.core.data import Observations
from fieldsdk.core.errors import InputError, WeightsError
from fieldsdk.io.videojson import write_video_json
from fieldsdk.result import Result, read_result
from fieldsdk.synth.toy import toy_sequence

import cli_errors

T, N = 6, 3


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> tuple[Path, Path]:
    """A toy clip (video.json with ground truth) and its result .npz."""
    d = tmp_path_factory.mktemp("clip")
    seq = toy_sequence(frames=T, players=N, seed=0, name="clip")
    o = seq.observations
    boxes = o.boxes.copy()
    boxes[:2, 1] = np.nan                                   # player 1 absent in frames 0-1: invalid there
    seq = seq.model_copy(update={"observations": Observations(boxes=boxes, keypoints_2d=o.keypoints_2d,
                                                              pose_3d=o.pose_3d)})
    video = write_video_json(seq, d / "clip.video.json")
    poses = Pipeline(initializer="ray-ground", refiner="none").run(seq).save(d / "p.npz")
    return video, poses


@pytest.fixture(scope="module")
def other_clip(tmp_path_factory) -> Path:
    """A clip of the same name but another shape than :func:`clip`."""
    d = tmp_path_factory.mktemp("other")
    return write_video_json(toy_sequence(frames=T + 2, players=N + 1, seed=1, name="clip"), d / "clip.video.json")


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


#: Python reprs an error line must not hold
REPRS = ("slice(", "np.float", "np.int", "Traceback", "['", "PosixPath")
one_line_error = partial(cli_errors.one_line_error, forbidden=REPRS)


def _z(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def rewrite(src: Path, dst: Path, meta_update: dict | None = None, **arrays) -> Path:
    data = _z(src)
    meta = json.loads(str(data["metadata"]))
    meta.update(meta_update or {})
    data["metadata"] = np.array(json.dumps(meta))
    data.update(arrays)
    np.savez(dst, **data)
    return dst


def _valid_index(poses: Path) -> tuple[int, int]:
    v = _z(poses)["valid"]
    f, n = (int(i) for i in np.argwhere(v)[0])
    return f, n


def _invalid_index(poses: Path) -> tuple[int, int]:
    v = _z(poses)["valid"]
    f, n = (int(i) for i in np.argwhere(~v)[0])
    return f, n


# -- 1. values fieldsdk run never writes ----------------------------------------------------------
def test_written_results_pass_the_value_check(clip):
    _, poses = clip
    z = _z(poses)
    assert z["valid"].any() and (~z["valid"]).any()          # the fixture has both kinds of player-frames
    read_result(poses)


@pytest.mark.parametrize("key", ["joints_world", "root_cam", "root_init_cam"])
def test_inf_in_a_result_is_refused(runner, clip, tmp_path, key):
    _, poses = clip
    f, n = _valid_index(poses)
    a = _z(poses)[key].copy()
    a[f, n, ..., 0] = np.inf
    bad = rewrite(poses, tmp_path / "inf.npz", **{key: a})
    for fmt, out in (("csv", "a.csv"), ("fifa-submission", "s.npz")):
        one_line_error(runner.invoke(cli, ["export", str(bad), "-f", fmt, "-o", str(tmp_path / out)]),
                       str(bad), f"field '{key}'", f"frame {f}", f"player {n}", "inf", "expected finite")
        assert not (tmp_path / out).exists()
    one_line_error(runner.invoke(cli, ["plot", str(bad), "-o", str(tmp_path / "f.png")]), f"field '{key}'", "inf")
    assert not (tmp_path / "f.png").exists()


def test_valid_without_any_finite_joint_is_refused(runner, clip, tmp_path):
    _, poses = clip
    f, n = _invalid_index(poses)
    z = _z(poses)
    valid, reason = z["valid"].copy(), z["invalid_reason"].copy()
    valid[f, n], reason[f, n] = True, 0                        # valid and OK, but all joints NaN
    bad = rewrite(poses, tmp_path / "v.npz", valid=valid, invalid_reason=reason)
    one_line_error(runner.invoke(cli, ["export", str(bad), "-f", "csv", "-o", str(tmp_path / "b.csv")]),
                   str(bad), "field 'joints_world'", f"frame {f}", f"player {n}", "every joint is NaN")
    assert not (tmp_path / "b.csv").exists()


def test_valid_with_some_nan_joints_is_accepted(clip, tmp_path):
    _, poses = clip
    f, n = _valid_index(poses)
    jw = _z(poses)["joints_world"].copy()
    jw[f, n, :4] = np.nan                                     # a relative pose missing some joints (not the hips)
    r = read_result(rewrite(poses, tmp_path / "some.npz", joints_world=jw))
    assert np.isfinite(r.root_world[f, n]).all()


def test_all_valid_flags_on_invalid_frames_are_refused(runner, clip, tmp_path):
    """The audit's r_validnan.npz: every player-frame flagged valid, the reasons left as they were."""
    _, poses = clip
    f, n = _invalid_index(poses)
    valid = np.ones((T, N), bool)
    bad = rewrite(poses, tmp_path / "vn.npz", valid=valid)
    line = one_line_error(runner.invoke(cli, ["export", str(bad), "-f", "csv", "-o", str(tmp_path / "b.csv")]),
                          str(bad), "field 'invalid_reason'", "valid", "expected 0 (OK)")
    assert "frame" in line and "player" in line


def test_invalid_with_finite_joints_or_ok_reason_is_refused(runner, clip, tmp_path):
    _, poses = clip
    f, n = _valid_index(poses)
    z = _z(poses)
    valid = z["valid"].copy()
    valid[f, n] = False                                       # joints finite, reason OK
    bad = rewrite(poses, tmp_path / "i.npz", valid=valid)
    one_line_error(runner.invoke(cli, ["export", str(bad), "-f", "csv", "-o", str(tmp_path / "c.csv")]),
                   "field 'invalid_reason'", f"frame {f}", f"player {n}", "invalid but its reason code is 0")
    reason = z["invalid_reason"].copy()
    reason[f, n] = 8
    bad = rewrite(poses, tmp_path / "j.npz", valid=valid, invalid_reason=reason)
    one_line_error(runner.invoke(cli, ["export", str(bad), "-f", "csv", "-o", str(tmp_path / "c.csv")]),
                   "field 'joints_world'", f"frame {f}", f"player {n}", "invalid (reason REFINER)", "finite joints")


# -- 2. the same result twice; sequence names -------------------------------------------------------
def test_same_result_twice_is_refused(runner, clip, tmp_path):
    pytest.importorskip("pandas")
    _, poses = clip
    for fmt, out in (("csv", "two.csv"), ("kloppy", "two.parquet")):
        one_line_error(runner.invoke(cli, ["export", str(poses), str(poses), "-f", fmt, "-o", str(tmp_path / out)]),
                       str(poses), "given twice")
        assert not (tmp_path / out).exists()
    copy = tmp_path / "copy.npz"
    copy.write_bytes(poses.read_bytes())
    one_line_error(runner.invoke(cli, ["export", str(poses), str(copy), "-f", "csv", "-o", str(tmp_path / "t.csv")]),
                   str(copy), "share a sequence name ('clip'")
    from fieldsdk.export import export

    r = read_result(poses)
    for fmt in ("csv", "kloppy"):
        with pytest.raises(InputError, match="share a sequence name"):
            export([r, r], tmp_path / "t2.csv", fmt)
    assert not (tmp_path / "t2.csv").exists()


@pytest.mark.parametrize("name", ["../../etc", "a/b", "..", ""])
def test_sequence_name_with_a_path_is_refused(runner, clip, tmp_path, name):
    _, poses = clip
    bad = rewrite(poses, tmp_path / "s.npz", {"sequence": name})
    one_line_error(runner.invoke(cli, ["export", str(bad), "-f", "fifa-submission", "-o", str(tmp_path / "s2.npz")]),
                   str(bad), "field 'metadata.sequence'", json.dumps(name), "path separator")
    assert not (tmp_path / "s2.npz").exists()


# -- 3. weights holding NaN, or values float16 cannot hold ----------------------------------------
SHIPPED = Path(__file__).resolve().parents[1] / "fieldsdk" / "refiners" / "shipped" / "mlp.safetensors"


def _weights(tmp_path: Path, name: str, edit) -> Path:
    from fieldsdk.refiners.weights import load_tensors, save_tensors

    tensors, meta = load_tensors(SHIPPED)
    meta.pop("tensors_sha256", None)
    tensors = {k: v.float() if v.is_floating_point() else v for k, v in tensors.items()}
    key = next(k for k, v in tensors.items() if v.is_floating_point())
    tensors[key] = edit(tensors[key].clone())
    return save_tensors(tmp_path / name, tensors, meta), key


def test_weights_with_nan_are_refused(runner, tmp_path):
    from fieldsdk.refiners.weights import load_model

    def nan(t):
        t.view(-1)[0] = float("nan")
        return t

    path, key = _weights(tmp_path, "wnan.safetensors", nan)
    with pytest.raises(WeightsError, match=f"tensor '{key}' holds 1 non-finite"):
        load_model(path)
    one_line_error(runner.invoke(cli, ["install-weights", str(path), str(tmp_path / "i.safetensors")]),
                   str(path), f"tensor '{key}'", "non-finite")
    assert not (tmp_path / "i.safetensors").exists()
    one_line_error(runner.invoke(cli, ["refiners", "--weights", str(path)]), str(path), f"tensor '{key}'")


def test_install_weights_refuses_a_float16_overflow(runner, tmp_path):
    def big(t):
        t.view(-1)[0] = 1e6
        return t

    path, key = _weights(tmp_path, "wbig.safetensors", big)
    one_line_error(runner.invoke(cli, ["install-weights", str(path), str(tmp_path / "i.safetensors")]),
                   str(path), f"tensor '{key}'", "float16", "float32")
    assert not (tmp_path / "i.safetensors").exists()
    ok = runner.invoke(cli, ["install-weights", str(path), str(tmp_path / "i.safetensors"), "--dtype", "float32"])
    assert ok.exit_code == 0, ok.output


# -- 4. output names that do not fit the format ----------------------------------------------------
@pytest.mark.parametrize("fmt,name,needs", [("kloppy", "x.txt", ".parquet or .csv"), ("csv", "x.weird", ".csv"),
                                            ("parquet", "x.weird", ".parquet"), ("parquet", "x.csv", ".parquet"),
                                            ("fifa-submission", "x.weird", ".npz")])
def test_export_suffix_must_fit_the_format(runner, clip, tmp_path, fmt, name, needs):
    _, poses = clip
    one_line_error(runner.invoke(cli, ["export", str(poses), "-f", fmt, "-o", str(tmp_path / name)]),
                   str(tmp_path / name), f"the {fmt} export writes a {needs} file")
    assert not (tmp_path / name).exists()


def test_install_weights_suffix(runner, tmp_path):
    one_line_error(runner.invoke(cli, ["install-weights", str(SHIPPED), str(tmp_path / "inst.txt")]),
                   "inst.txt", ".safetensors")
    assert not (tmp_path / "inst.txt").exists()


# -- 5a. a result and a clip that do not belong together: both named ----------------------------------
def test_mismatched_clip_names_both_files(runner, clip, other_clip, tmp_path):
    _, poses = clip
    for args in (["export", str(poses), "-f", "csv", "-v", str(other_clip), "-o", str(tmp_path / "x.csv")],
                 ["plot", str(poses), "-v", str(other_clip), "-o", str(tmp_path / "x.png")],
                 ["evaluate", str(other_clip), "--pred", str(poses), "-q"]):
        one_line_error(runner.invoke(cli, args), str(poses), str(other_clip), "do not belong together")


# -- 5b/c. Result.load of things that are no result .npz; FIFA arrays holding text -------------------
def test_load_npy_text_and_pickle(clip, tmp_path):
    video, _ = clip
    np.save(tmp_path / "x.npy", np.zeros(3))
    with pytest.raises(InputError, match=r"holds one \.npy array .*not a result \.npz") as info:
        Result.load(tmp_path / "x.npy")
    assert "TypeError" not in str(info.value) and "context manager" not in str(info.value)
    with pytest.raises(InputError, match=r"format is 'fieldsdk.video' \(a clip: video.json.*not a result") as info:
        Result.load(video)
    assert "pickle" not in info.value.detail
    (tmp_path / "junk.npz").write_text("junk")
    with pytest.raises(InputError, match="found text starting 'junk'") as info:
        Result.load(tmp_path / "junk.npz")
    assert "pickle" not in info.value.detail
    (tmp_path / "bin.npz").write_bytes(bytes([0xff, 0xfe, 0x00, 0x01]) * 8)
    with pytest.raises(InputError, match="unknown bytes"):
        Result.load(tmp_path / "bin.npz")
    (tmp_path / "p.npz").write_bytes(pickle.dumps([1, 2]))
    with pytest.raises(InputError, match="a Python pickle"):
        Result.load(tmp_path / "p.npz")


def test_fifa_array_holding_text(tmp_path):
    from fieldsdk.io.fifa import _load_array

    (tmp_path / "boxes.npy").write_text("junk")
    with pytest.raises(InputError, match="found text starting 'junk', not .npy/.npz data") as info:
        _load_array(tmp_path / "boxes.npy")
    assert "pickle" not in info.value.detail and info.value.file == str(tmp_path / "boxes.npy")


# -- 5d. kloppy --teams names the file and the player --------------------------------------------------
@pytest.mark.parametrize("value,shown", [("left", '"left"'), (5, "5")])
def test_kloppy_teams_bad_label(runner, clip, tmp_path, value, shown):
    pytest.importorskip("kloppy")
    _, poses = clip
    pid = read_result(poses).player_ids[0] if read_result(poses).player_ids else "0"
    teams = tmp_path / "t.json"
    teams.write_text(json.dumps({pid: value}))
    one_line_error(runner.invoke(cli, ["export", str(poses), "-f", "kloppy", "--teams", str(teams),
                                       "-o", str(tmp_path / "k.parquet")]),
                   str(teams), "field 'teams'", f"player '{pid}'", "'home' or 'away'", f"got {shown}")


# -- 5e/g. plot options ---------------------------------------------------------------------------------
def test_skeleton3d_player_out_of_range_names_it(runner, clip, tmp_path):
    _, poses = clip
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", "skeleton3d", "-p", str(N),
                                       "-o", str(tmp_path / "f.png")]),
                   "field 'players'", f"player index {N} is out of range", f"there are {N} tracks")


@pytest.mark.parametrize("kind", ["top", "trajectories", "overlay"])
def test_player_option_refused_where_unused(runner, clip, tmp_path, kind):
    video, poses = clip
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-v", str(video), "-k", kind, "-p", "17",
                                       "-o", str(tmp_path / "f.png")]),
                   f"--player does not apply to --kind {kind}", "skeleton3d and heatmap", code=2)
    assert not (tmp_path / "f.png").exists()


@pytest.mark.parametrize("kind", ["trajectories", "heatmap"])
@pytest.mark.parametrize("frame", ["2", "99"])
def test_frame_refused_where_unused(runner, clip, tmp_path, kind, frame):
    _, poses = clip                                  # these kinds draw every frame of --frames
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", kind, "-f", frame, "-o", str(tmp_path / "f.png")]),
                   f"--frame does not apply to --kind {kind}", "top, skeleton3d and overlay", code=2)
    assert not (tmp_path / "f.png").exists()


@pytest.mark.parametrize("kind", ["top", "skeleton3d"])
def test_frame_out_of_range_refused(runner, clip, tmp_path, kind):
    _, poses = clip
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", kind, "-f", "99", "-o", str(tmp_path / "f.png")]),
                   "frame 99 is out of range", f"{T} frames")


@pytest.mark.parametrize("kind", ["top", "skeleton3d"])
@pytest.mark.parametrize("frames", ["a:b", "5:2"])
def test_frames_refused_where_unused_or_malformed(runner, clip, tmp_path, kind, frames):
    _, poses = clip
    line = one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", kind, "--frames", frames,
                                              "-o", str(tmp_path / "f.png")]), "--frames", code=2)
    assert ("START:STOP" in line) if frames == "a:b" else ("trajectories and heatmap" in line)


def test_malformed_frames_refused_whatever_the_kind(runner, clip, tmp_path):
    _, poses = clip
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", "top", "--frames", "x", "-o", str(tmp_path / "f.png")]),
                   "--frames", "START:STOP", code=2)


def test_teams_and_image_refused_where_unused(runner, clip, tmp_path):
    _, poses = clip
    teams = tmp_path / "t.json"
    teams.write_text("{}")
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", "heatmap", "--teams", str(teams),
                                       "-o", str(tmp_path / "f.png")]), "--teams does not apply", code=2)
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", "top", "--image", str(teams),
                                       "-o", str(tmp_path / "f.png")]), "--image does not apply", "overlay", code=2)


@pytest.mark.parametrize("value,shown", [(5, "a JSON number"), ("", "an empty string"), (None, "a JSON null")])
def test_plot_team_labels_must_be_non_empty_strings(runner, clip, tmp_path, value, shown):
    _, poses = clip
    pid = (read_result(poses).player_ids or ["0"])[0]
    teams = tmp_path / "t.json"
    teams.write_text(json.dumps({pid: value}))
    one_line_error(runner.invoke(cli, ["plot", str(poses), "-k", "top", "--teams", str(teams),
                                       "-o", str(tmp_path / "f.png")]),
                   str(teams), f"player '{pid}'", "non-empty string", shown)


# -- 5f. evaluate --pred twice -----------------------------------------------------------------------------
def test_evaluate_same_prediction_twice(runner, clip):
    video, poses = clip
    line = one_line_error(runner.invoke(cli, ["evaluate", str(video), "--pred", str(poses), "--pred", str(poses),
                                              "-q"]), str(poses), "given twice")
    assert "LABEL=REFINER" not in line


# -- 5h. the Python API ---------------------------------------------------------------------------------------
def test_run_all_takes_one_name_and_process_refuses_a_path(clip):
    video, _ = clip
    pipe = Pipeline(initializer="ray-ground", refiner="none")
    assert [r.sequence for r in pipe.run_all(video, sequences="clip")] == ["clip"]
    with pytest.raises(InputError, match=r"use run\(\)"):
        pipe.process(str(video))
    with pytest.raises(InputError, match=r"use run\(\)"):
        pipe.process(Path(video))
