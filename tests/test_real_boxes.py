"""benchmarks/real_boxes.py: apparent height of a box on the pitch, checked against OpenCV projection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bench_module import load_benchmark

rb = load_benchmark("real_boxes")


def _camera():
    K = np.array([[3000.0, 0, 960], [0, 3000.0, 540], [0, 0, 1]])
    dist = np.array([0.2, 0.5, 0.0, 0.0, 0.0])
    C = np.array([0.0, -75.0, 15.0])
    fwd = np.array([0.0, 75.0, -15.0]) / np.linalg.norm([0.0, 75.0, -15.0])
    right = np.array([1.0, 0.0, 0.0])
    down = np.cross(fwd, right)
    R = np.stack((right, down, fwd))
    return K, dist, R, -R @ C


def _box_of_segment(foot, height, K, dist, R, t):
    pts = np.stack((foot, foot + [0, 0, height]))
    uv = cv2.projectPoints(pts, cv2.Rodrigues(R)[0], t, K, dist)[0].reshape(2, 2)
    return np.array([uv[0, 0] - 20, uv[1, 1], uv[0, 0] + 20, uv[0, 1]])


class TestApparentHeight:
    def test_recovers_a_vertical_segment_projected_by_opencv(self):
        K, dist, R, t = _camera()
        feet = [np.array([x, y, 0.0]) for x, y in ((0, 0), (-8, 5), (10, -12), (3, 20))]
        boxes = np.stack([_box_of_segment(f, h, K, dist, R, t) for f, h in zip(feet, (1.6, 1.8, 1.95, 2.1))])
        np.testing.assert_allclose(rb.apparent_heights(boxes, K, dist, R, t), [1.6, 1.8, 1.95, 2.1], atol=2e-3)

    def test_a_box_above_the_horizon_is_left_out(self):
        K, dist, R, t = _camera()
        box = np.array([[900.0, -900.0, 940.0, -800.0]])   # bottom ray points up: never meets the pitch
        assert rb.apparent_heights(box, K, dist, R, t).shape == (0,)

    def test_empty(self):
        K, dist, R, t = _camera()
        assert rb.apparent_heights(np.zeros((0, 4)), K, dist, R, t).shape == (0,)


def test_dynamics_of_still_boxes_are_zero():
    b = np.tile(np.array([100.0, 200.0, 150.0, 300.0]), (10, 3, 1))
    dh, d2, a50, a25, a75 = rb.box_dynamics(b)
    assert dh == 0 and d2 == 0 and a50 == pytest.approx(0.5)


def test_without_shared_data_it_says_where_it_looked(tmp_path, capsys):
    assert rb.main(["--shared-data", str(tmp_path)]) == 2
    assert "no real boxes under" in capsys.readouterr().err


@pytest.mark.realdata
def test_broadcast_boxes_stand_like_the_real_ones(shared_data, tmp_path):
    """The ``broadcast`` family's apparent height lies within 4 cm of the real FIFA boxes' median."""
    fifa = shared_data / "fifa-light-2026"
    if not (fifa / "boxes").is_dir():
        pytest.skip(f"no real boxes under {fifa / 'boxes'}")
    from fieldsdk.synth import SynthConfig, generate_dataset

    real_h, _ = rb.real_statistics(fifa)
    generate_dataset(tmp_path / "b", 3, 200, seed=2, split=False, config=SynthConfig(frames=200, noise={"box": "broadcast"}),
                     progress=False)
    sim_h, _ = rb.simulated_statistics(str(tmp_path / "b"))
    assert abs(np.median(sim_h) - np.median(real_h)) < 0.04
