"""Re-simulation (``fieldsdk adapt --method simulate --set motion=clips``): world motion seen again
through a clip's cameras with the simulator's observation models."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fieldsdk.core.data import pose_root
from fieldsdk.core.errors import InputError
from fieldsdk.core.joints import foot_clearance
from fieldsdk.refiners.weights import load_model
from fieldsdk.synth import SynthConfig
from fieldsdk.synth.config import NoiseConfig
from fieldsdk.synth.scene import simulate
from fieldsdk.training.resimulation import estimated_motion, resimulate
from fieldsdk.training.simulated_adaptation import SimulateConfig, adapt_by_simulation, noise_config

from tests.test_simulated_adaptation import FAST, _clip, _tiny


def _clean_clip(seed=4, frames=80):
    return simulate(SynthConfig(frames=frames, noise=NoiseConfig(enabled=False)), seed=seed)


class TestResimulate:
    def test_the_exact_motion_through_the_same_cameras_gives_the_simulated_clip_again(self):
        clip = _clean_clip()
        seq = clip.sequence
        gt = seq.joints_world_gt
        seen = np.isfinite(gt).all(axis=(2, 3))
        again = resimulate(seq, gt, seen, NoiseConfig(enabled=False), seed=4)
        o, a = seq.observations, again.observations
        assert again.player_ids == seq.player_ids
        np.testing.assert_array_equal(a.joint_valid, o.joint_valid)       # the same occlusion draws
        np.testing.assert_allclose(a.keypoints_2d, o.keypoints_2d, atol=1e-9)
        np.testing.assert_allclose(a.boxes, o.boxes, atol=1e-9)
        np.testing.assert_allclose(a.pose_3d, o.pose_3d, atol=1e-9)
        np.testing.assert_array_equal(again.joints_world_gt, gt)

    def test_keypoints_are_the_motion_projected_by_opencv(self):
        seq = _clean_clip(seed=5).sequence
        gt = seq.joints_world_gt
        again = resimulate(seq, gt, np.isfinite(gt).all(axis=(2, 3)), NoiseConfig(enabled=False), seed=1)
        c, kp = seq.cameras, again.observations.keypoints_2d
        f, n = 40, int(np.nonzero(np.isfinite(kp[40, :, 0, 0]))[0][0])
        rvec, _ = cv2.Rodrigues(c.R[f])
        ref, _ = cv2.projectPoints(gt[f, n], rvec, c.t[f], c.K[f], np.r_[c.dist[f], 0.0, 0.0])
        ok = again.observations.joint_valid[f, n]
        np.testing.assert_allclose(kp[f, n][ok], ref[:, 0][ok], atol=1e-6)

    def test_only_the_given_player_frames_are_observed_and_noise_is_drawn(self):
        seq = _clean_clip(seed=6).sequence
        gt = seq.joints_world_gt
        seen = np.isfinite(gt).all(axis=(2, 3))
        seen[20:30, 0] = False
        again = resimulate(seq, gt, seen, noise_config({"family2d": ("drift", 1.0), "family3d": ("bone-bias", 1.0),
                                                        "box": ("padded", 1.0)}), seed=2)
        assert not np.isfinite(again.observations.boxes[20:30, 0]).any()
        assert not np.isfinite(again.joints_world_gt[20:30, 0]).any()
        ok = again.observations.joint_valid
        d = np.abs(again.observations.keypoints_2d - seq.observations.keypoints_2d)[ok & seq.observations.joint_valid]
        assert d.mean() > 0.5                                                # the drift family moved them


class TestEstimatedMotion:
    def test_fills_short_gaps_holds_missing_joints_and_leaves_long_gaps(self):
        gt = _clean_clip(seed=7, frames=120).sequence.joints_world_gt
        n = int(np.nonzero(np.isfinite(gt[:, :, 0, 0]).all(0))[0][0])      # a player seen throughout
        j = gt.copy()
        j[50:55, n] = np.nan                                                 # a 5-frame gap: filled
        j[70:100, n] = np.nan                                                # a 30-frame gap: left out
        j[:, n, 7] = np.nan                                                  # a joint never seen...
        j[10, n, 7] = gt[10, n, 7]                                           # ...but once: held from there
        est, seen = estimated_motion(j, smooth_s=0.0)
        assert seen[50:55, n].all() and not seen[70:100, n].any() and seen[:50, n].all()
        root_err = np.linalg.norm(pose_root(est[50:55, n]) - pose_root(gt[50:55, n]), axis=-1)
        assert root_err.max() < 0.05                                         # linear over 0.1 s
        off = est[:, n, 7] - pose_root(est[:, n])
        np.testing.assert_allclose(off[seen[:, n]], np.broadcast_to(gt[10, n, 7] - pose_root(gt[10:11, n])[0],
                                                                    off[seen[:, n]].shape), atol=1e-9)
        others = [k for k in range(25) if k != 7]
        np.testing.assert_allclose(est[:50, n, others], gt[:50, n, others], atol=1e-12)

    def test_puts_sunken_feet_on_the_pitch_and_keeps_flights(self):
        gt = _clean_clip(seed=7, frames=120).sequence.joints_world_gt
        n = int(np.nonzero(np.isfinite(gt[:, :, 0, 0]).all(0))[0][0])
        j = gt[:, n:n + 1].copy()
        j[..., 2] -= 0.09                                                    # a root estimated too low
        bump = np.zeros(120)
        bump[60:80] = 0.4 * np.sin(np.linspace(0, np.pi, 20))               # a flight of up to 40 cm
        j[..., 2] += bump[:, None, None]
        est, seen = estimated_motion(j, smooth_s=0.0)
        clearance = foot_clearance(est[:, 0])
        grounded = foot_clearance(gt[:, n]) < 1e-9
        np.testing.assert_allclose(clearance[grounded & (bump == 0)], 0.0, atol=1e-9)
        assert clearance[65:75].min() > 0.25                                 # the flight stays in the air
        raw, _ = estimated_motion(j, smooth_s=0.0, ground=False)
        np.testing.assert_allclose(foot_clearance(raw[:, 0])[grounded & (bump == 0)], -0.09, atol=1e-9)

    def test_smoothing_removes_jitter_not_the_motion(self):
        gt = _clean_clip(seed=8, frames=120).sequence.joints_world_gt
        rng = np.random.default_rng(0)
        noisy = gt + rng.normal(0, 0.03, gt.shape)
        est, seen = estimated_motion(noisy, ground=False)
        err = lambda x: np.nanmean(np.linalg.norm(x - gt, axis=-1)[seen])   # noqa: E731
        assert err(est) < 0.6 * err(noisy)
        # the feet put on the pitch from a jittery estimate: lifted by well under a centimetre
        est, seen = estimated_motion(gt + rng.normal(0, 0.01, gt.shape))
        assert abs(np.mean((est - gt)[..., 2][seen])) < 0.008

    def test_refuses_arrays_of_another_shape(self):
        with pytest.raises(InputError, match=r"world joints must be \(T, N, 25, 3\)"):
            estimated_motion(np.zeros((10, 2, 17, 3)))


def test_adapting_on_the_clips_own_motion_needs_and_uses_the_estimate(tmp_path):
    model = load_model(_tiny(tmp_path))
    seqs = [_clip(30, frames=100)]
    cfg = FAST.model_copy(update={"motion": "clips", "min_gain": 0.0})
    with pytest.raises(InputError, match="re-simulates the source pipeline's estimate"):
        adapt_by_simulation(model, seqs, cfg, progress=False, log=lambda s: None)
    calls = []

    def estimate(s):
        calls.append(s.name)
        return s.joints_world_gt                                             # a perfect estimate

    _, summary = adapt_by_simulation(model, seqs, cfg, progress=False, log=lambda s: None, estimate=estimate)
    assert calls == ["c30"] and summary["steps_run"] == 4
    assert SimulateConfig(motion="both").motion == "both"
    with pytest.raises(ValueError):
        SimulateConfig(motion="mocap")
