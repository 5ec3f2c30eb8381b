"""The held-out observation model (fieldsdk.synth.blind) on a tiny hand-built scene.

The scene is made here, not by the simulator: walking 25-joint skeletons seen by a level
pinhole camera at 12-60 m (players about 50-260 px tall), 50 fps.
"""

from __future__ import annotations

import numpy as np
import pytest

from fieldsdk.core.joints import FOOT_JOINTS, root_of
from fieldsdk.synth.blind import blind_observations

F, CX, CY, CAM_H = 1800.0, 960.0, 540.0, 1.5  # focal px, principal point, camera height (m)

#: standing pose, body frame: x to the player's left as the camera sees it, y up, z away from camera
STAND = np.array([
    [0, 1.62, -0.08], [0, 1.48, 0], [-0.19, 1.45, 0], [-0.22, 1.15, 0], [-0.24, 0.88, -0.02],
    [0.19, 1.45, 0], [0.22, 1.15, 0], [0.24, 0.88, -0.02], [0, 0.95, 0], [-0.1, 0.95, 0],
    [-0.1, 0.5, -0.02], [-0.1, 0.08, 0], [0.1, 0.95, 0], [0.1, 0.5, -0.02], [0.1, 0.08, 0],
    [-0.03, 1.66, -0.08], [0.03, 1.66, -0.08], [-0.07, 1.64, 0], [0.07, 1.64, 0],
    [0.12, 0.02, -0.15], [0.16, 0.02, -0.13], [0.1, 0.03, 0.05],
    [-0.12, 0.02, -0.15], [-0.16, 0.02, -0.13], [-0.1, 0.03, 0.05]])
LEG_R, LEG_L, ARM_R, ARM_L = [10, 11, 22, 23, 24], [13, 14, 19, 20, 21], [3, 4], [6, 7]


def _scene(T: int = 250, N: int = 8, fps: float = 50.0, gap: bool = True):
    """uv (T, N, 25, 2), boxes (T, N, 4), pose (T, N, 25, 3), present (T, N) of walking players."""
    t = np.arange(T) / fps
    depth = np.linspace(12.0, 60.0, N)
    x0 = np.linspace(-3.0, 3.0, N) * depth / 12.0
    speed = np.where(np.arange(N) % 2, 1.4, -1.2)
    body = np.broadcast_to(STAND, (T, N, 25, 3)).copy()
    phase = 2 * np.pi * 1.8 * t[:, None] + np.arange(N)[None]
    swing = 0.25 * np.sin(phase)[..., None]
    body[..., LEG_R, 2] += swing * np.linspace(0.4, 1, 5)
    body[..., LEG_L, 2] -= swing * np.linspace(0.4, 1, 5)
    body[..., ARM_R, 2] -= 0.6 * swing
    body[..., ARM_L, 2] += 0.6 * swing
    cam = np.stack([body[..., 0] + (x0 + speed * t[:, None])[..., None],
                    CAM_H - body[..., 1], body[..., 2] + depth[None, :, None]], -1)
    uv = F * cam[..., :2] / cam[..., 2:] + np.array([CX, CY])
    boxes = np.concatenate([uv.min(2), uv.max(2)], -1)
    pose = cam - root_of(cam)[..., None, :]
    present = np.ones((T, N), bool)
    if gap:
        present[100:130, 3] = False
        present[:20, 5] = False
        for a in (uv, boxes, pose):
            a[~present] = np.nan
    return uv, boxes, pose, present


@pytest.fixture(scope="module")
def scene():
    return _scene()


@pytest.fixture(scope="module")
def out(scene):
    uv, boxes, pose, present = scene
    return blind_observations(uv, boxes, pose, present, 50.0, np.random.default_rng(7))


def test_shapes_dtypes_and_finiteness(scene, out):
    uv, boxes, pose, present = scene
    kp, missing, p3, bx = out
    T, N = present.shape
    assert kp.shape == (T, N, 25, 2) and p3.shape == (T, N, 25, 3) and bx.shape == (T, N, 4)
    assert missing.shape == (T, N, 25) and missing.dtype == bool
    assert kp.dtype == p3.dtype == bx.dtype == np.float64
    assert np.isfinite(kp[present]).all() and np.isfinite(p3[present]).all() and np.isfinite(bx[present]).all()
    assert missing[~present].all() and np.isnan(bx[~present]).all()


def test_deterministic_given_the_generator(scene, out):
    again = blind_observations(*scene, 50.0, np.random.default_rng(7))
    other = blind_observations(*scene, 50.0, np.random.default_rng(8))
    for a, b, c in zip(out, again, other):
        assert np.array_equal(a, b, equal_nan=True)
    assert not np.allclose(out[0], other[0], equal_nan=True)
    assert not np.allclose(out[2], other[2], equal_nan=True)


def test_pose_root_relative_and_boxes_ordered(scene, out):
    present = scene[3]
    _, _, p3, bx = out
    assert np.abs(root_of(p3[present])).max() < 1e-9
    assert (bx[present][:, 2] > bx[present][:, 0]).all() and (bx[present][:, 3] > bx[present][:, 1]).all()


def _rel_2d(scene, out) -> tuple[np.ndarray, np.ndarray]:
    uv, boxes, _, present = scene
    kp, missing = out[0], out[1]
    h = boxes[..., 3] - boxes[..., 1]
    rel = np.linalg.norm(kp - uv, axis=-1) / h[..., None]
    return rel, present[..., None] & ~missing


def test_error_magnitudes_are_sane(scene, out):
    uv, boxes, pose, present = scene
    rel, seen = _rel_2d(scene, out)
    assert 0.005 < np.median(rel[seen]) < 0.10
    assert np.percentile(rel[seen], 99) < 0.6  # heavy tails (swaps, hijacks) but bounded
    err3 = np.linalg.norm(out[2] - pose, axis=-1)[present]
    assert 0.01 < np.median(err3) < 0.30 and np.percentile(err3, 99) < 1.0
    h = (boxes[..., 3] - boxes[..., 1])[present]
    box_err = np.abs(out[3] - boxes)[present] / h[:, None]
    assert 0.002 < np.median(box_err) < 0.15
    frac = out[1][present].mean()
    assert 0.002 < frac < 0.4
    feet = out[1][present][:, list(FOOT_JOINTS)].mean()
    assert feet > out[1][present][:, [0, 1, 2, 5]].mean()  # feet drop out more than the torso


def test_small_players_are_harder_relative_to_their_size(scene, out):
    rel, seen = _rel_2d(scene, out)
    small, large = np.median(rel[:, -1][seen[:, -1]]), np.median(rel[:, 0][seen[:, 0]])
    assert small > large


def _lag1(err: np.ndarray, ok: np.ndarray) -> float:
    """Pooled lag-1 correlation of per-series demeaned errors err (T, S) over frames ok (T, S)."""
    e = err - np.nanmean(np.where(ok, err, np.nan), axis=0)
    both = ok[1:] & ok[:-1]
    a, b = e[1:][both], e[:-1][both]
    return float(np.corrcoef(a, b)[0, 1])


def test_errors_are_temporally_correlated(scene, out):
    uv, boxes, pose, present = scene
    T = present.shape[0]
    e2 = (out[0] - uv).reshape(T, -1)
    ok2 = np.repeat(present[..., None], 50, -1).reshape(T, -1)
    assert _lag1(e2, ok2) > 0.3
    e3 = (out[2] - pose).reshape(T, -1)
    assert _lag1(e3, np.repeat(present[..., None], 75, -1).reshape(T, -1)) > 0.3
    eb = (out[3] - boxes).reshape(T, -1)
    assert _lag1(eb, np.repeat(present[..., None], 4, -1).reshape(T, -1)) > 0.3
    # but not frozen: frame-to-frame changes exist
    assert np.nanmedian(np.abs(np.diff(e2, axis=0))) > 1e-3


def test_edge_cases_single_frame_single_player_other_fps():
    uv, boxes, pose, present = _scene(T=1, N=1, gap=False)
    kp, missing, p3, bx = blind_observations(uv, boxes, pose, present, 50.0, np.random.default_rng(0))
    assert np.isfinite(kp).all() and np.isfinite(p3).all() and np.isfinite(bx).all()
    uv, boxes, pose, present = _scene(T=60, N=3, fps=25.0, gap=False)
    present[:, 1] = False  # a track that is never present, NaN everywhere
    uv[:, 1] = boxes[:, 1] = pose[:, 1] = np.nan
    kp, missing, p3, bx = blind_observations(uv, boxes, pose, present, 25.0, np.random.default_rng(1))
    assert np.isfinite(kp[present]).all() and np.isfinite(p3[present]).all() and np.isfinite(bx[present]).all()
    assert missing[:, 1].all() and np.abs(root_of(p3[present])).max() < 1e-9


def _crossing(T: int = 200, fps: float = 50.0):
    """Two same-size players crossing in front of each other (track 1 slightly behind)."""
    t = np.arange(T) / fps
    xs = np.stack([-4 + 2 * t, 4 - 2 * t], 1)
    body = np.broadcast_to(STAND, (T, 2, 25, 3)).copy()
    cam = np.stack([body[..., 0] + xs[..., None], CAM_H - body[..., 1],
                    body[..., 2] + np.array([20.0, 20.6])[None, :, None]], -1)
    uv = F * cam[..., :2] / cam[..., 2:] + np.array([CX, CY])
    return uv, np.concatenate([uv.min(2), uv.max(2)], -1), cam - root_of(cam)[..., None, :], np.ones((T, 2), bool)


def test_occlusion_and_identity_switches_at_a_crossing():
    uv, boxes, pose, present = _crossing()
    switched, behind, front = 0, [], []
    for seed in range(60):
        kp, missing, p3, bx = blind_observations(uv, boxes, pose, present, 50.0, np.random.default_rng(seed))
        centre_err = np.abs(0.5 * (bx[..., 0] + bx[..., 2]) - 0.5 * (boxes[..., 0] + boxes[..., 2]))
        switched += bool((centre_err > 40).any())  # the track followed the other player
        behind.append(missing[85:115, 1].mean())
        front.append(missing[85:115, 0].mean())
    assert 0 < switched < 25  # about 8 % per close encounter
    assert np.mean(behind) > 2 * np.mean(front) + 0.05


# -- wired into the simulator ----------------------------------------------------------------------
@pytest.mark.parametrize("model", ["blind", "blind2"])
def test_simulator_held_out_model_keeps_the_ground_truth_and_changes_the_observations(model):
    from fieldsdk.synth import SynthConfig, generate_sequence
    from fieldsdk.synth.config import NoiseConfig

    fam = generate_sequence(SynthConfig(frames=80), seed=3, name="c")
    bl = generate_sequence(SynthConfig(frames=80, noise=NoiseConfig(model=model)), seed=3, name="c")
    np.testing.assert_array_equal(fam.joints_world_gt, bl.joints_world_gt)
    np.testing.assert_array_equal(fam.cameras.K, bl.cameras.K)
    a, b = fam.observations, bl.observations
    assert a.shape == b.shape and not np.allclose(a.boxes, b.boxes, equal_nan=True)
    ok = b.joint_valid
    assert ok.mean() > 0.5 and np.isfinite(b.keypoints_2d[ok]).all() and np.isfinite(b.pose_3d[ok]).all()


@pytest.mark.parametrize("model", ["blind", "blind2"])
def test_training_refuses_data_of_the_held_out_models(tmp_path, model):
    import json

    from fieldsdk.core.errors import InputError
    from fieldsdk.training.dataset import load_split_sequences

    (tmp_path / "train").mkdir()
    (tmp_path / "synth_manifest.json").write_text(json.dumps({"config": {"noise": {"model": model}}}))
    with pytest.raises(InputError, match=f"held-out '{model}' observation model"):
        load_split_sequences(tmp_path, "train")
