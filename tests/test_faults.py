"""Faults: ``kill -9`` at a chosen point of every writing command, a full disk, a read-only
output directory. Never a half-written file under a final name; ``train --resume`` after a
kill continues exactly; errors are one line.

The kill point is deterministic: ``FIELDSDK_TEST_KILL_AT=NAME[#K]`` makes
:mod:`fieldsdk.io.atomic` SIGKILL the process just before it renames a temporary into a file
named NAME (the K-th time). Each command runs in a forked child process (a real process,
really killed, that needs no fresh start-up). Data: fieldsdk's toy scene and simulator
(simulated, not real).
"""

from __future__ import annotations

import errno
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from fieldsdk.cli import cli
from fieldsdk.io import atomic
from fieldsdk.io.outputs import write_result
from fieldsdk.result import read_result
from fieldsdk.io.videojson import write_video_json
from fieldsdk.pipeline import Pipeline
from fieldsdk.refiners import weights
from fieldsdk.refiners.weights import load_tensors
from fieldsdk.synth.toy import toy_sequence
from fieldsdk.training import load_config, train

from refiner_data import write_data_root

TINY = ["--set", 'net={"channels": 16, "blocks": 1, "head_hidden": 8}', "--set", "optim.batch_size=16",
        "--set", "optim.steps_per_epoch=2", "--set", "threads=1"]


def fieldsdk(args: list[str], kill_at: str | None = None) -> int:
    """Run the CLI in a forked child process (this one's imports already loaded, so it starts
    at once), with the kill hook set to ``kill_at``; its exit status (negative: killed by
    that signal)."""
    pid = os.fork()
    if pid == 0:                                    # the child: never returns to pytest
        code = 70
        try:
            os.environ[atomic.KILL_ENV] = kill_at or ""
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            cli.main(args=[str(a) for a in args], prog_name="fieldsdk", standalone_mode=False)
            code = 0
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def killed(status: int) -> bool:
    return status == -signal.SIGKILL


def parts(directory: Path) -> list[Path]:
    return sorted(directory.rglob(".*.part"))


def one_line_error(res, *needles: str) -> str:
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("Error:")]
    assert len(lines) == 1, res.output
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture()
def video(tmp_path) -> Path:
    return write_video_json(toy_sequence(frames=6, players=3, seed=0, name="clip"), tmp_path / "clip.video.json")


# -- the hook itself ----------------------------------------------------------------------------
def test_kill_hook_is_inert_unless_the_name_matches(tmp_path, monkeypatch):
    monkeypatch.setenv(atomic.KILL_ENV, "other.txt")
    with atomic.atomic_path(tmp_path / "a.txt") as tmp:
        Path(tmp).write_text("a")
    assert (tmp_path / "a.txt").read_text() == "a" and parts(tmp_path) == []


# -- kill -9 per command ------------------------------------------------------------------------
def test_kill_during_run_writing_leaves_no_output(tmp_path, video):
    out = tmp_path / "out" / "poses.npz"
    proc = fieldsdk(["run", video, "-o", out, "-q"], kill_at="poses.npz")
    assert killed(proc), proc
    assert not out.exists()                       # the complete temporary was never renamed
    assert [p.name.startswith(".poses.npz.") for p in parts(out.parent)] == [True]
    # the same run again writes the whole file
    res = CliRunner().invoke(cli, ["run", str(video), "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    ref = Pipeline().run(video)
    np.testing.assert_array_equal(read_result(out).joints_world, ref.joints_world)


def test_the_next_run_removes_what_a_killed_streamed_write_left(tmp_path):
    """A FIFA clip streams its arrays into a hidden ``.NAME.*.parts`` directory; kill -9 leaves it (and the
    complete ``.part`` archive); the run that writes NAME next (here --resume) removes both."""
    from fieldsdk.io.fifa import write_fifa_dir

    root = write_fifa_dir(tmp_path / "clips", [toy_sequence(frames=40, players=3, seed=1, name="s1")])
    out = tmp_path / "out"
    proc = fieldsdk(["run", root, "-r", "none", "-q", "--out", f"{out}/", "--chunk-frames", "16"], kill_at="s1.npz")
    assert killed(proc), proc
    left = sorted(p.name.rsplit(".", 1)[-1] for p in out.iterdir())
    assert not (out / "s1.npz").exists() and left == ["part", "parts"], left
    res = CliRunner().invoke(cli, ["run", str(root), "-r", "none", "-q", "--resume", "--out", f"{out}/",
                                   "--chunk-frames", "16"])
    assert res.exit_code == 0, res.output
    assert [p.name for p in out.iterdir()] == ["s1.npz"]


def test_kill_during_export_leaves_no_output(tmp_path, video):
    pytest.importorskip("pandas")
    res_file = write_result(Pipeline().run(video), tmp_path / "clip.npz")
    out = tmp_path / "table.csv"
    proc = fieldsdk(["export", res_file, "-f", "csv", "-o", out], kill_at="table.csv")
    assert killed(proc), proc
    assert not out.exists() and len(parts(tmp_path)) == 1


def test_kill_during_synth_then_rerun_gives_the_clean_data_set(tmp_path):
    args = ["synth", "-n", "2", "-f", "30", "-q", "--set", "players.players=6"]
    # the second clip's files are written, its line in sequences.txt is not
    proc = fieldsdk([*args, "-o", tmp_path / "a"], kill_at="sequences.txt#2")
    assert killed(proc), proc
    a = tmp_path / "a"
    assert (a / "sequences.txt").read_text().split() == ["stadium00-0000"]   # only whole clips are listed
    assert not (a / "synth_manifest.json").exists()
    for f in a.rglob("*.npy"):
        np.load(f, allow_pickle=False)            # every file under its final name is whole
    res = CliRunner().invoke(cli, [*args, "-o", str(a)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, [*args, "-o", str(tmp_path / "b")])
    assert res.exit_code == 0, res.output
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and not p.name.endswith(".part"))
    assert files == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    for rel in files:
        if rel.suffix == ".npy":
            np.testing.assert_array_equal(np.load(a / rel), np.load(tmp_path / "b" / rel))


@pytest.mark.slow
def test_kill_during_train_then_resume_continues_exactly(tmp_path):
    data = write_data_root(tmp_path / "data", sizes=(("train", 2), ("val", 1)), frames=50)
    run = tmp_path / "run"
    args = ["train", data, "--out", run, "--quiet", *TINY, "--set", "optim.epochs=3"]
    # killed with epoch 2's checkpoint complete but not yet renamed into last.safetensors
    proc = fieldsdk(args, kill_at="last.safetensors#2")
    assert killed(proc), proc
    assert json.loads((run / "last.json").read_text())["epoch"] == 0
    res = CliRunner().invoke(cli, [*map(str, args), "--resume"])
    assert res.exit_code == 0, res.output
    assert "resumed after epoch 1 " in res.output
    overrides = {"net": {"channels": 16, "blocks": 1, "head_hidden": 8}, "optim.batch_size": 16,
                 "optim.steps_per_epoch": 2, "threads": 1, "optim.epochs": 3}
    straight = train(load_config("tcn", overrides), data, tmp_path / "straight", progress=False, log=lambda m: None)
    for name in ("last.safetensors", "model.safetensors"):
        ta, _ = load_tensors(tmp_path / "straight" / name)
        tb, _ = load_tensors(run / name)
        for k in ta:
            torch.testing.assert_close(ta[k], tb[k], rtol=0, atol=0)
    hist = [{k: v for k, v in r.items() if not k.endswith("_s") and "per_s" not in k}
            for r in json.loads((run / "history.json").read_text())]
    ref = [{k: v for k, v in r.items() if not k.endswith("_s") and "per_s" not in k}
           for r in json.loads((tmp_path / "straight" / "history.json").read_text())]
    assert hist == ref and straight["epochs_run"] == 3


def test_resume_trusts_the_state_inside_the_checkpoint(tmp_path):
    """Killed between the renames of last.safetensors and last.json: the tensors' own state wins."""
    data = write_data_root(tmp_path / "data", sizes=(("train", 1), ("val", 1)), frames=40)
    overrides = {"net": {"channels": 16, "blocks": 1, "head_hidden": 8}, "optim.batch_size": 16,
                 "optim.steps_per_epoch": 1, "threads": 1, "optim.epochs": 2}
    train(load_config("tcn", overrides), data, tmp_path / "r", progress=False, log=lambda m: None)
    state = json.loads((tmp_path / "r" / "last.json").read_text())
    (tmp_path / "r" / "last.json").write_text(json.dumps({**state, "epoch": 0}))   # lagging copy
    out = train(load_config("tcn", {**overrides, "optim.epochs": 2}), data, tmp_path / "r", resume=True,
                progress=False, log=lambda m: None)
    assert out["epochs_run"] == 2 and len(json.loads((tmp_path / "r" / "history.json").read_text())) == 2


# -- full disk, read-only directory -------------------------------------------------------------
def _full_disk(write_some):
    def fake(*args, **kwargs):
        write_some(*args, **kwargs)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return fake


def _partial_to_handle(fh, *args, **kwargs):
    fh.write(b"\x93NUMPY partial")


def _read_only(monkeypatch):
    def refuse(*args, dir=None, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(dir))
    monkeypatch.setattr(atomic.tempfile, "mkstemp", refuse)


@pytest.mark.parametrize("fault", ["full-disk", "read-only"])
def test_run_full_disk_and_read_only(tmp_path, video, monkeypatch, fault):
    out = tmp_path / "out"
    out.mkdir()
    if fault == "full-disk":
        monkeypatch.setattr(np, "savez_compressed", _full_disk(_partial_to_handle))
    else:
        _read_only(monkeypatch)
    res = CliRunner().invoke(cli, ["run", str(video), "-o", str(out / "p.npz")])
    one_line_error(res, "could not write output", "No space left" if fault == "full-disk" else "Permission denied")
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("fault", ["full-disk", "read-only"])
def test_export_full_disk_and_read_only(tmp_path, video, monkeypatch, fault):
    pd = pytest.importorskip("pandas")
    res_file = write_result(Pipeline().run(video), tmp_path / "clip.npz")
    out = tmp_path / "out"
    out.mkdir()
    if fault == "full-disk":
        monkeypatch.setattr(pd.DataFrame, "to_csv", _full_disk(lambda self, p, **kw: Path(p).write_text("a,b\n1")))
    else:
        _read_only(monkeypatch)
    res = CliRunner().invoke(cli, ["export", str(res_file), "-f", "csv", "-o", str(out / "t.csv")])
    line = one_line_error(res, "the disk is full" if fault == "full-disk" else "permission denied",
                          "nothing was written")
    assert str(out / "t.csv" if fault == "full-disk" else out) in line
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("fault", ["full-disk", "read-only"])
def test_synth_full_disk_and_read_only(tmp_path, monkeypatch, fault):
    if fault == "full-disk":
        monkeypatch.setattr(np, "save", _full_disk(_partial_to_handle))
    else:
        _read_only(monkeypatch)
    res = CliRunner().invoke(cli, ["synth", "-n", "1", "-f", "20", "-q", "-o", str(tmp_path / "s")])
    one_line_error(res, "the disk is full" if fault == "full-disk" else "permission denied")
    s = tmp_path / "s"
    assert not (s / "sequences.txt").exists() and parts(s) == []
    for f in (p for p in s.rglob("*") if p.is_file()):       # at most whole files (a camera .npz, the marker)
        if f.suffix == ".json":
            json.loads(f.read_text())                       # the unfinished data set's settings
        else:
            getattr(np.load(f, allow_pickle=False), "close", lambda: None)()


@pytest.mark.parametrize("fault", ["full-disk", "read-only"])
def test_train_full_disk_and_read_only(tmp_path, monkeypatch, fault):
    data = write_data_root(tmp_path / "data", sizes=(("train", 1), ("val", 1)), frames=40)
    if fault == "full-disk":
        monkeypatch.setattr(weights, "save_file",
                            _full_disk(lambda t, filename, metadata=None: Path(filename).write_bytes(b"partial")))
    else:
        _read_only(monkeypatch)
    res = CliRunner().invoke(cli, ["train", str(data), "--out", str(tmp_path / "run"), "--quiet", *TINY,
                                   "--set", "optim.epochs=1"])
    one_line_error(res, "the disk is full" if fault == "full-disk" else "permission denied")
    assert not (tmp_path / "run").exists() or [p for p in (tmp_path / "run").rglob("*") if p.is_file()] == []


def test_train_failing_on_its_input_leaves_no_out_directory(tmp_path):
    data = tmp_path / "data"
    (data / "train").mkdir(parents=True)
    res = CliRunner().invoke(cli, ["train", str(data), "--out", str(tmp_path / "run"), "--quiet"])
    assert res.exit_code == 1 and res.stderr.startswith("Error:"), res.output
    assert not (tmp_path / "run").exists()


def test_a_write_error_names_the_output_asked_for_not_its_hidden_temporary(tmp_path, video, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()

    def refuse(*args, dir=None, prefix="", suffix="", **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), f"{dir}/{prefix}x1y2{suffix}")
    monkeypatch.setattr(atomic.tempfile, "mkstemp", refuse)
    res = CliRunner().invoke(cli, ["run", str(video), "-o", str(out / "p.npz")])
    assert res.exit_code == 1 and f"{out / 'p.npz'}: could not write output (Permission denied)" in res.output
    assert ".part" not in res.output
    assert atomic.user_path(str(out / ".p.npz.abc.part"), [out / "q.npz", out / "p.npz"]) == str(out / "p.npz")
    assert atomic.user_path(str(out / "other.txt"), [out / "p.npz"]) == str(out / "other.txt")
    assert atomic.user_path(None, [out / "p.npz"]) == str(out / "p.npz")
