"""Bad options and bad input get one clear line (file, field, frame/player, what was expected), never a
traceback, a garbage result or a file that was promised but not written."""

from __future__ import annotations

import copy
import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from fieldsdk import InputError, WeightsError
from fieldsdk.cli import cli
from fieldsdk.io import fifa
from fieldsdk.io.videojson import read_video_json, write_video_json
from fieldsdk.refiners.weights import WEIGHTS_DIR, load_model, load_tensors, save_tensors
from fieldsdk.synth.toy import toy_sequence

import cli_errors
from refiner_data import write_data_root

#: the smallest training the other tests run: a tiny TCN, one epoch of one step
TINY = ["--set", 'net={"channels": 16, "blocks": 1, "head_hidden": 8}', "--set", "optim.batch_size=8",
        "--set", "optim.epochs=1", "--set", "optim.steps_per_epoch=1", "--quiet"]


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture(scope="module")
def data_root(tmp_path_factory) -> Path:
    return write_data_root(tmp_path_factory.mktemp("bad_options"), sizes=(("train", 1), ("val", 1), ("test", 1)),
                           frames=50, players=3)


@pytest.fixture()
def video(tmp_path) -> Path:
    return write_video_json(toy_sequence(frames=6, players=3, seed=0, name="clip"), tmp_path / "clip.video.json")


#: Python reprs an error line must not hold
REPRS = ("np.float",)
one_line_error = partial(cli_errors.one_line_error, forbidden=REPRS)


def edited(video: Path, path: Path, **fields) -> Path:
    doc = json.loads(video.read_text())
    doc.update(fields)
    path.write_text(json.dumps(doc))
    return path


# -- 1. the optimiser's and the schedule's numbers ------------------------------------------
@pytest.mark.parametrize("setting, needle", [
    ("optim.lr=-1", "greater than 0"), ("optim.lr=nan", "finite"), ("optim.lr=0", "greater than 0"),
    ("optim.weight_decay=-0.1", "greater than or equal to 0"), ("optim.grad_clip=0", "greater than 0"),
    ("optim.grad_clip=inf", "finite"), ("optim.min_lr_ratio=nan", "finite"), ("loss.root=inf", "finite"),
    ("window=0", "greater than or equal to 1"), ("stride=0", "greater than or equal to 1")])
def test_bad_optimiser_settings_are_refused_by_the_config(runner, data_root, tmp_path, setting, needle):
    res = runner.invoke(cli, ["train", str(data_root), "--set", setting, *TINY, "--out", str(tmp_path / "r")])
    one_line_error(res, f"field '{setting.split('=')[0]}'", needle)
    assert not (tmp_path / "r").exists()


def test_a_stride_longer_than_the_window_is_refused(runner, data_root, tmp_path):
    res = runner.invoke(cli, ["train", str(data_root), "--set", "stride=50", *TINY, "--out", str(tmp_path / "r")])
    line = one_line_error(res, "stride: 50 is more than the window of 41 frames", "1 <= stride <= window")
    assert "field ''" not in line and "Value error" not in line


# -- 2. a diverged run -------------------------------------------------------------------------
def test_a_diverged_run_fails_and_claims_no_model(runner, data_root, tmp_path):
    out = tmp_path / "div"
    res = runner.invoke(cli, ["train", str(data_root), *TINY, "--set", "optim.lr=1e30", "--out", str(out)])
    line = one_line_error(res, "training diverged", "non-finite loss", "lower learning rate", "optim.lr")
    assert "no model was written" in line
    assert not (out / "model.safetensors").exists() and '"model"' not in res.stdout
    history = json.loads((out / "history.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"history.json holds {c}"))
    assert history[0]["val_root_error_cm"] is None


# -- 3. --resume without a checkpoint, an unwritable --install ----------------------------------
def test_resume_without_a_checkpoint_says_it_starts_from_scratch(runner, data_root, tmp_path):
    res = runner.invoke(cli, ["train", str(data_root), *TINY, "--resume", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert "no checkpoint" in res.output and "starting from scratch" in res.output
    assert (tmp_path / "r" / "model.safetensors").is_file()
    again = runner.invoke(cli, ["train", str(data_root), *TINY, "--resume", "--out", str(tmp_path / "r")])
    assert again.exit_code == 0 and "starting from scratch" not in again.output


def test_an_unwritable_install_path_is_refused_before_training(runner, data_root, tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a directory")
    install = blocker / "tcn.safetensors"
    res = runner.invoke(cli, ["train", str(data_root), *TINY, "--out", str(tmp_path / "r"),
                              "--install", str(install)])
    line = one_line_error(res, str(install), "--install")
    assert ".part" not in line and "data:" not in res.output and not (tmp_path / "r").exists()


# -- 4. bench-refiners: --threads, a split without ground truth ---------------------------------
@pytest.mark.parametrize("threads", ["0", "-3"])
def test_threads_must_be_positive(runner, data_root, threads):
    res = runner.invoke(cli, ["bench-refiners", str(data_root), "--threads", threads, "--model", "none",
                              "--max-sequences", "1"])
    assert res.exit_code == 2 and "--threads" in res.output and "range" in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


def test_bench_refiners_names_a_sequence_without_ground_truth(runner, tmp_path):
    root = write_data_root(tmp_path / "d", sizes=(("test", 1),), frames=20, players=2)
    for f in (root / "test" / "joints_3d_gt").iterdir():
        f.unlink()
    (root / "test" / "joints_3d_gt").rmdir()
    res = runner.invoke(cli, ["bench-refiners", str(root), "--model", "none", "--max-sequences", "1"])
    one_line_error(res, str(root / "test"), "sequence 'test0'", "no ground truth")


# -- 5. synth: a damaged camera file, a config that is not a JSON object -----------------------
def test_synth_names_a_damaged_camera_file(runner, tmp_path):
    good = fifa.write_fifa_dir(tmp_path / "f", [toy_sequence(frames=4, players=2, name="c")]) / "cameras" / "c.npz"
    cams = tmp_path / "cams"
    cams.mkdir()
    (cams / "x.npz").write_bytes(good.read_bytes()[:200])
    res = runner.invoke(cli, ["synth", "--out", str(tmp_path / "s"), "-n", "1", "-f", "10", "--cameras", str(cams), "-q"])
    one_line_error(res, str(cams / "x.npz"), "not a readable camera .npz")
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("text, kind", [("[1, 2]", "a list"), ('"noise"', "a string")])
def test_synth_config_must_be_a_json_object(runner, tmp_path, text, kind):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(text)
    res = runner.invoke(cli, ["synth", "--out", str(tmp_path / "s"), "-n", "1", "-f", "10", "--config", str(cfg), "-q"])
    one_line_error(res, str(cfg), "expected a JSON object", "mapping of settings", kind)


# -- 6. fps ----------------------------------------------------------------------------------
@pytest.mark.parametrize("fps, needle", [(1e12, "less than or equal to 1000"), (0, "greater than or equal to 1"),
                                         (-5, "greater than or equal to 1"), (0.5, "greater than or equal to 1")])
def test_video_json_fps_must_be_plausible(runner, video, tmp_path, fps, needle):
    bad = edited(video, tmp_path / "fps.video.json", fps=fps)
    with pytest.raises(InputError, match="fps"):
        read_video_json(bad)
    res = runner.invoke(cli, ["run", str(bad), "-r", "none", "-q", "--out", str(tmp_path / "f.npz")])
    one_line_error(res, str(bad), "field 'fps'", needle)
    assert not (tmp_path / "f.npz").exists()
    assert read_video_json(edited(video, tmp_path / "ok.video.json", fps=1000)).fps == 1000


# -- 7. weights with a bad spec ----------------------------------------------------------------
def _weights(tmp_path: Path, edit) -> Path:
    tensors, meta = load_tensors(WEIGHTS_DIR / "tcn.safetensors")
    meta = copy.deepcopy(meta)
    meta.pop("tensors_sha256")
    edit(meta["spec"])
    return save_tensors(tmp_path / "w.safetensors", tensors, meta)


@pytest.mark.parametrize("edit, field, needle", [
    (lambda s: s.update(window=0), "spec.window", "greater than or equal to 1"),
    (lambda s: s.update(stride=0), "spec.stride", "greater than or equal to 1"),
    (lambda s: s.update(stride=50), "spec", "stride 50 is more than the window of 41 frames"),
    (lambda s: s["target_stats"]["std"].__setitem__(0, 1e30), "spec.target_stats.std", "below 100 m"),
    (lambda s: s["target_stats"]["std"].__setitem__(1, 0.0), "spec.target_stats.std", "> 0"),
    (lambda s: s["target_stats"]["mean"].__setitem__(2, float("nan")), "spec.target_stats.mean", "finite"),
    (lambda s: s["feature_stats"]["std"].__setitem__(5, 0.0), "spec.feature_stats.std", "> 0"),
    (lambda s: s["feature_stats"]["mean"].__setitem__(3, float("inf")), "spec.feature_stats.mean", "finite"),
])
def test_weights_spec_is_validated_on_load(runner, video, tmp_path, edit, field, needle):
    w = _weights(tmp_path, edit)
    with pytest.raises(WeightsError, match=field.replace(".", r"\.")) as exc:
        load_model(w)
    assert str(w) in str(exc.value) and needle in str(exc.value)
    res = runner.invoke(cli, ["run", str(video), "-r", "tcn", "-R", f"weights={w}", "-q", "--out", str(tmp_path / "w.npz")])
    one_line_error(res, str(w), f"field '{field}'", needle)
    assert not (tmp_path / "w.npz").exists()


# -- 8. duplicate player ids ------------------------------------------------------------------
def test_duplicate_player_ids_are_refused(runner, video, tmp_path):
    bad = edited(video, tmp_path / "dup.video.json", player_ids=["A", "B", "A"])
    res = runner.invoke(cli, ["run", str(bad), "-r", "none", "-q", "--out", str(tmp_path / "d.npz")])
    one_line_error(res, str(bad), "field 'player_ids'", "'A'", "tracks 0 and 2")
    assert not (tmp_path / "d.npz").exists()
    assert read_video_json(edited(video, tmp_path / "ok.video.json", player_ids=["A", "B", "C"])).player_ids == ["A", "B", "C"]


# -- 9. output names ---------------------------------------------------------------------------
@pytest.fixture()
def fifa_dir(tmp_path) -> Path:
    seqs = [toy_sequence(frames=5, players=3, seed=i, name=n) for i, n in enumerate(("s1", "s2"))]
    return fifa.write_fifa_dir(tmp_path / "fifa", seqs)


def test_a_trailing_slash_means_a_directory(runner, video, fifa_dir, tmp_path):
    for name in ("out.v2/", "newdir/"):
        res = runner.invoke(cli, ["run", str(video), "-r", "none", "-q", "--out", f"{tmp_path}/{name}"])
        assert res.exit_code == 0, res.output
        assert (tmp_path / name / "clip.npz").is_file()
    assert not (tmp_path / "newdir.npz").exists()
    res = runner.invoke(cli, ["run", str(fifa_dir), "-r", "none", "-q", "--format", "fifa-submission",
                              "--out", str(tmp_path / "sub.d") + "/"])
    assert res.exit_code == 0 and (tmp_path / "sub.d" / "submission.npz").is_file()
    res = runner.invoke(cli, ["run", str(fifa_dir), "-r", "none", "-q", "--out", str(tmp_path / "all.v3") + "/"])
    assert res.exit_code == 0 and sorted(p.name for p in (tmp_path / "all.v3").iterdir()) == ["s1.npz", "s2.npz"]


def test_an_output_file_needs_the_formats_suffix(runner, video, fifa_dir, tmp_path):
    res = runner.invoke(cli, ["run", str(video), "-r", "none", "-q", "--out", str(tmp_path / "p.txt")])
    one_line_error(res, str(tmp_path / "p.txt"), "must end in .npz", "'/'")
    res = runner.invoke(cli, ["run", str(video), "-r", "none", "-q", "--format", "json", "--out", str(tmp_path / "p.txt")])
    one_line_error(res, "must end in .json")
    res = runner.invoke(cli, ["run", str(fifa_dir), "-r", "none", "-q", "--format", "fifa-submission",
                              "--out", str(tmp_path / "sub.txt")])
    one_line_error(res, str(tmp_path / "sub.txt"), "must end in .npz")
    assert not (tmp_path / "p.txt").exists() and not (tmp_path / "sub.txt").exists()


def test_an_empty_folder_says_no_clip_first(runner, tmp_path):
    (tmp_path / "emptyd").mkdir()
    res = runner.invoke(cli, ["run", str(tmp_path / "emptyd"), "-q", "--out", str(tmp_path / "x.npz")])
    one_line_error(res, "no clip here")


def test_a_failed_run_leaves_no_empty_output_directory(runner, fifa_dir, tmp_path):
    path = fifa_dir / "skel_3d" / "s1.npy"
    np.save(path, np.load(path)[:, :, :24])
    res = runner.invoke(cli, ["run", str(fifa_dir), "-r", "none", "-q", "--out", str(tmp_path / "o" / "deep") + "/"])
    one_line_error(res, str(path), "expected shape")
    assert not (tmp_path / "o").exists()
    (tmp_path / "mine").mkdir()          # a directory the user made is kept, empty or not
    runner.invoke(cli, ["run", str(fifa_dir), "-r", "none", "-q", "--out", str(tmp_path / "mine")])
    assert (tmp_path / "mine").is_dir()
