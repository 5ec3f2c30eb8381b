"""benchmarks/error_timescales.py: its span finder, its hip-ray move, and that it runs."""

import numpy as np

from bench_module import load_benchmark
from fieldsdk.core.joints import root_of
from fieldsdk.synth.toy import toy_sequence
from refiner_data import write_data_root

mod = load_benchmark("error_timescales")


def test_spans_are_the_runs_of_valid_frames():
    v = np.array([0, 1, 1, 0, 0, 1, 1, 1, 0, 1], bool)
    assert mod.spans(v) == [(1, 3), (5, 8), (9, 10)]
    assert mod.spans(np.zeros(4, bool)) == [] and mod.spans(np.ones(3, bool)) == [(0, 3)]


def test_the_true_root_stays_on_the_true_hip_ray():
    """Noise-free keypoints: the true root moved onto the hip ray at its own depth is where it was."""
    seq = toy_sequence(frames=5, players=3, seed=1)
    gt = root_of(seq.joints_world_gt)
    np.testing.assert_allclose(mod.hip_ray_roots(seq, gt), gt, atol=2e-3)


def test_runs_on_toy_clips(tmp_path, capsys):
    root = write_data_root(tmp_path / "data", sizes=(("test", 2),))
    mod.main([str(root / "test"), "--refiner", "none"])
    out = capsys.readouterr().out
    assert "slow (0.5 s low-pass)" in out and str(root / "test") in out
