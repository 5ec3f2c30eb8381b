"""The examples run on built-in generated data, and their metrics are right on known motion."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from fieldsdk import Pipeline
from fieldsdk.joints import root_of
from fieldsdk.toy import template_skeleton, toy_sequence

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tactics():
    return _load("tactical_analysis")


def test_convex_hull_and_area(tactics):
    rng = np.random.default_rng(0)
    square = np.array([(0, 0), (4, 0), (4, 3), (0, 3)], float)
    pts = np.concatenate((square, rng.uniform([0, 0], [4, 3], (30, 2)), [(2, 0), (4, 1.5)]))
    hull = tactics.convex_hull(pts)
    assert sorted(map(tuple, hull)) == sorted(map(tuple, square))
    assert tactics.polygon_area(hull) == pytest.approx(12.0)
    spatial = pytest.importorskip("scipy.spatial")
    cloud = rng.normal(size=(200, 2)) * [20, 10]
    assert tactics.polygon_area(tactics.convex_hull(cloud)) == pytest.approx(spatial.ConvexHull(cloud).volume)
    assert tactics.polygon_area(tactics.convex_hull(square[:2])) == 0.0


def test_team_shape(tactics):
    xy = np.array([[(0, 0), (10, 0), (10, 20), (0, 20), (50, 50)],
                   [(0, 0), (1, 1), (np.nan, np.nan), (np.nan, np.nan), (5, 5)]], float)
    s = tactics.team_shape(xy, np.array([True, True, True, True, False]))
    assert s["hull_area"][0] == pytest.approx(200) and s["width"][0] == 20 and s["depth"][0] == 10
    assert np.allclose(s["centroid"][0], (5, 10))
    assert np.isnan(s["hull_area"][1]) and s["players"][1] == 2


def test_speeds_sprints_and_distance_on_known_motion(tactics):
    fps = 50.0
    v = np.concatenate((np.full(150, 8.0), np.full(150, 2.0)))          # 3 s sprint, 3 s jog
    x = np.concatenate(([0.0], np.cumsum(v[1:]) / fps))
    xy = np.stack((x, np.zeros_like(x)), -1)[:, None, :]
    speed = tactics.speeds(xy, fps, smooth_s=0.0)
    assert np.allclose(speed[1:150, 0], 8.0) and np.allclose(speed[151:, 0], 2.0)
    assert np.nansum(speed) / fps == pytest.approx(x[-1])
    sp = tactics.sprints(tactics.speeds(xy, fps, smooth_s=0.5), fps)
    assert len(sp) == 1 and sp[0]["player"] == 0
    assert sp[0]["start_s"] == pytest.approx(0.0, abs=0.1) and sp[0]["end_s"] == pytest.approx(3.0, abs=0.3)
    assert sp[0]["peak_speed"] == pytest.approx(8.0, abs=1e-6)
    assert tactics.sprints(speed[:40], fps) == []                        # 0.8 s above 7 m/s is no sprint


def test_jump_height(tactics):
    fps, T = 50.0, 200
    lift = np.zeros(T)
    t = np.arange(20) / 19.0
    lift[100:120] = 0.45 * 4 * t * (1 - t)                              # a 0.4 s jump, apex 0.45 m
    joints = np.stack([template_skeleton(np.array([1.0, 2.0]), 0.3, 1.8, lift=h) for h in lift])[:, None]
    j = tactics.jumps(joints, fps)
    assert len(j) == 1 and j[0]["height_m"] == pytest.approx(0.45 * 4 * (9 / 19) * (10 / 19), abs=1e-9)
    assert j[0]["takeoff_s"] == pytest.approx(100 / fps, abs=0.1)
    assert tactics.jumps(joints[:90], fps) == []


def test_team_labels(tactics):
    res = Pipeline().run(toy_sequence(frames=5, players=4))
    assert tactics.team_labels(res, ["a", "b", "a", "b"]) == ["a", "b", "a", "b"]
    assert set(tactics.team_labels(res)) <= {"side -x", "side +x"}
    res2 = res.model_copy(update={"player_ids": ["RED-1", "RED-2", "BLUE-1", "BLUE-7"]})
    assert tactics.team_labels(res2) == ["RED", "RED", "BLUE", "BLUE"]


def test_analyse_distances_match_ground_truth(tactics):
    seq = toy_sequence(frames=100, players=5, seed=2)
    res = Pipeline().run(seq)
    report = tactics.analyse(res, smooth_s=0.0)
    gt = root_of(seq.joints_world_gt)[..., :2]
    want = np.linalg.norm(np.diff(gt, axis=0), axis=-1).sum(0)
    got = np.array([p["distance_m"] for p in report["players"]])
    assert np.allclose(got, want, rtol=1e-4)
    assert all(p["sprints"] == 0 and p["max_jump_m"] == 0.0 for p in report["players"])  # walkers
    assert "hull m2" in tactics.format_report(report)


def test_tactical_analysis_runs_on_generated_data(tactics, tmp_path, capsys):
    report = tactics.main(["--seconds", "2", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "not a real match" in out and "hull m2" in out
    assert report["players"] and report["teams"]
    assert json.loads((tmp_path / "report.json").read_text())["sequence"] == report["sequence"]
    assert (tmp_path / "trajectories.png").stat().st_size > 10_000
