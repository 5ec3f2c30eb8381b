"""Slow stages report per-frame progress through the stage API, and `fieldsdk run` shows it."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from fieldsdk import Pipeline
from fieldsdk.cli import cli
from fieldsdk.io.videojson import write_video_json
from fieldsdk.synth.toy import toy_sequence


def _clip(tmp_path_factory, players: int):
    path = tmp_path_factory.mktemp("progress") / f"long{players}.video.json"
    write_video_json(toy_sequence(frames=1500, players=players, seed=1, name="long"), path)
    return path


@pytest.fixture(scope="module")
def long_clip(tmp_path_factory):
    return _clip(tmp_path_factory, 3)


@pytest.fixture(scope="module")
def wide_clip(tmp_path_factory):
    """More players: box-height's chunks (4,096 player-frames) then cover fewer frames each."""
    return _clip(tmp_path_factory, 12)


def _calls(pipe: Pipeline, path) -> list[tuple[int, int]]:
    calls: list[tuple[int, int]] = []
    list(pipe.run_all(path, progress=lambda done, total: calls.append((done, total))))
    return calls


@pytest.mark.parametrize("initializer,refiner,batch,clip", [("ray-ground", "tcn", 16, "long_clip"),
                                                            ("box-height", "none", None, "wide_clip")])
def test_slow_stages_report_moving_progress(request, initializer, refiner, batch, clip):
    cfg = {"batch_size": batch} if batch else {}
    calls = _calls(Pipeline(initializer=initializer, refiner=refiner, refiner_config=cfg),
                   request.getfixturevalue(clip))
    assert calls and all(total == 1500 for _, total in calls)
    done = [d for d, _ in calls]
    assert len(set(done)) >= 5, f"progress never moved: {sorted(set(done))}"
    assert done[-1] == 1500 and min(done) < 1500


def test_progress_is_unset_after_the_run(long_clip):
    pipe = Pipeline(refiner="none")
    _calls(pipe, long_clip)
    assert all(stage.progress is None for stage in pipe.stages())


def test_cli_run_shows_a_moving_per_frame_bar(long_clip, tmp_path):
    res = CliRunner().invoke(cli, ["run", str(long_clip), "--refiner", "tcn", "-R", "batch_size=16",
                                   "--out", str(tmp_path / "p.npz")])
    assert res.exit_code == 0, res.output
    # tqdm redraws the bar in place ("\r"); several distinct frame counts mean it moved
    counts = {int(m) for m in __import__("re").findall(r"frames:\s+\d+%\|[^|]*\|\s*(\d+)/1500", res.stderr)}
    assert len(counts) >= 3, res.stderr[-500:]
    assert np.load(tmp_path / "p.npz")["joints_world"].shape[0] == 1500


def test_run_summary_counts_add_up(long_clip):
    """present = valid + invalid reasons; evaluated + valid without ground truth = valid."""
    r = Pipeline().run(long_clip)
    r = r.model_copy(update={"joints_world_gt": np.where(np.arange(1500)[:, None, None, None] < 1000,
                                                          r.joints_world_gt, np.nan)})
    s = r.summary()
    assert s["valid"] + sum(s["invalid"].values()) == s["player_frames_present"]
    line = r.format_summary()
    without = s["valid"] - s["metrics"]["evaluated"] - s["valid_hip_missing"]
    assert without > 0 and f"{s['metrics']['evaluated']:,} evaluated against ground truth ({without:,} valid " \
        "without ground truth" in line
    if s["valid_hip_missing"]:
        assert f"{s['valid_hip_missing']:,} valid but not scored: a hip missing in the relative pose)" in line
