"""The ``skeleton-fit`` initializer: the relative skeleton fitted to every joint's ray, lowest feet on the pitch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fieldsdk import Pipeline
from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Observations, Sequence
from fieldsdk.core.joints import AIRBORNE_M, FOOT_JOINTS, root_of
from fieldsdk.core.validity import Invalid
from fieldsdk.initializers.ray_ground import ray_ground_sequence
from fieldsdk.initializers.skeleton_fit import fit_roots, skeleton_fit_sequence, track_median
from fieldsdk.synth import SynthConfig, generate_sequence
from fieldsdk.synth.config import NoiseConfig

FEET = np.asarray(FOOT_JOINTS)


@pytest.fixture(scope="module")
def exact():
    return generate_sequence(SynthConfig(frames=120, noise=NoiseConfig(enabled=False)), seed=4, name="exact")


@pytest.fixture(scope="module")
def noisy():
    return [generate_sequence(SynthConfig(frames=200), seed=s, name=f"n{s}") for s in (21, 22)]


def _world(seq: Sequence, root_cam: np.ndarray) -> np.ndarray:
    c = seq.cameras
    return geo.camera_to_world(torch.from_numpy(root_cam), torch.from_numpy(c.R), torch.from_numpy(c.t)).numpy()


def _grounded(seq: Sequence) -> np.ndarray:
    """A foot exactly on the pitch and observed (one hidden or out of the image leaves a higher foot lowest)."""
    z = seq.joints_world_gt[:, :, FEET, 2]
    on = np.where(np.isfinite(z), z, np.inf) < 1e-6
    return (on & seq.observations.joint_valid[:, :, FEET]).any(-1)


def _random_problem(rng, M=40, J=25):
    """Players 20-60 m in front of a camera 15 m up: rays of exact joints, plane and lowest feet."""
    pitch = np.deg2rad(rng.uniform(10, 25, M))
    # camera axes: x right, y down, z forward; the pitch's vertical n points down-ish in y and toward -z
    normal = np.stack((np.zeros(M), -np.cos(pitch), -np.sin(pitch)), -1)
    height = 15.0
    plane = -height * np.ones(M)                                         # n . X = plane on the pitch
    pose = rng.normal(0, 0.3, (M, J, 3))
    along = np.einsum("ma,mja->mj", normal, pose[:, FEET])
    low = along.min(-1)
    depth = rng.uniform(20, 60, M)
    root = np.stack((rng.uniform(-10, 10, M), np.zeros(M), depth), -1)
    root += normal * (plane - low - np.einsum("ma,ma->m", normal, root))[:, None]     # lowest foot on the pitch
    joints = root[:, None] + pose
    rays = joints / np.linalg.norm(joints, axis=-1, keepdims=True)
    return rays, np.ones((M, J), bool), pose, normal, plane, low, root


class TestFitRoots:
    def test_exact_rays_give_the_root_and_unit_scale(self):
        rays, valid, pose, normal, plane, low, root = _random_problem(np.random.default_rng(0))
        r, s = fit_roots(rays, valid, pose, normal, plane, low)
        np.testing.assert_allclose(r, root, atol=1e-8)
        np.testing.assert_allclose(s, 1.0, atol=1e-9)

    def test_matches_a_direct_constrained_least_squares(self):
        """One unweighted solve equals the minimiser found through the constraint's null space."""
        rng = np.random.default_rng(1)
        rays, valid, pose, normal, plane, low, _ = _random_problem(rng, M=12)
        rays = rays + rng.normal(0, 2e-3, rays.shape)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        valid[:, :5] = rng.random((12, 5)) > 0.5
        lam = 0.7
        r, s = fit_roots(rays, valid, pose, normal, plane, low, scale_prior=lam, iterations=1)
        for m in range(12):
            a = np.r_[normal[m], low[m]]
            x0 = a * plane[m] / (a @ a)                                   # a particular solution
            basis = np.linalg.svd(a[None])[2][1:].T                       # (4, 3) null space of a
            rows, rhs = [], []
            for j in np.flatnonzero(valid[m]):
                P = np.eye(3) - np.outer(rays[m, j], rays[m, j])
                B = np.c_[P, P @ pose[m, j]]                              # residual = B x
                rows.append(B @ basis)
                rhs.append(-B @ x0)
            rows.append(np.sqrt(lam) * np.r_[0, 0, 0, 1.0][None] @ basis)
            rhs.append(np.sqrt(lam) * (np.r_[1.0] - np.r_[0, 0, 0, 1.0] @ x0))
            z = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)[0]
            x = x0 + basis @ z
            np.testing.assert_allclose(r[m], x[:3], atol=1e-7)
            np.testing.assert_allclose(s[m], x[3], atol=1e-9)

    def test_an_outlying_joint_counts_little(self):
        rng = np.random.default_rng(2)
        rays, valid, pose, normal, plane, low, root = _random_problem(rng)
        bad = rays.copy()
        bad[:, 4] = rays[:, 20]                                           # a wrist's keypoint on a foot
        plain, _ = fit_roots(bad, valid, pose, normal, plane, low, iterations=1)
        robust, _ = fit_roots(bad, valid, pose, normal, plane, low, iterations=8)
        e_plain = np.linalg.norm(plain - root, axis=-1)
        e_robust = np.linalg.norm(robust - root, axis=-1)
        assert np.median(e_robust) < 0.5 * np.median(e_plain)

    def test_a_scaled_pose_is_absorbed_by_the_scale(self):
        rays, valid, pose, normal, plane, low, root = _random_problem(np.random.default_rng(3))
        r, s = fit_roots(rays, valid, pose / 1.08, normal, plane, low / 1.08, scale_prior=0.0)
        np.testing.assert_allclose(s, 1.08, rtol=1e-7)
        np.testing.assert_allclose(r, root, atol=1e-7)

    def test_no_valid_joint_is_nan_not_an_error(self):
        rays, valid, pose, normal, plane, low, _ = _random_problem(np.random.default_rng(4), M=3)
        valid[1] = False
        r, s = fit_roots(rays, valid, pose, normal, plane, low, scale_prior=0.0)
        assert np.isfinite(r[[0, 2]]).all() and np.isnan(r[1]).all() and np.isnan(s[1])


class TestSkeletonFitSequence:
    def test_exact_observations_give_the_true_root(self, exact):
        est = skeleton_fit_sequence(exact, foot_band_m=1e-9)               # the lowest foot alone on the pitch
        err = np.linalg.norm(_world(exact, est.root_cam) - root_of(exact.joints_world_gt), axis=-1)
        on = est.valid & _grounded(exact)
        assert on.sum() > 500
        assert np.median(err[on]) < 1e-5 and np.percentile(err[on], 99) < 1e-3
        np.testing.assert_allclose(est.extras["scale"][on], 1.0, atol=1e-3)
        # the ground point is the chosen foot's position: root = ground - offset, as with ray-ground
        off = np.take_along_axis(exact.observations.pose_3d, est.extras["foot_joint"][..., None, None], 2)[:, :, 0]
        np.testing.assert_allclose((est.extras["ground_cam"] - off)[est.valid], est.root_cam[est.valid], atol=1e-9)

    def test_codes_and_validity_are_ray_grounds(self, noisy):
        seq = noisy[0]
        est, rg = skeleton_fit_sequence(seq), ray_ground_sequence(seq, foot="pose-band")
        np.testing.assert_array_equal(est.code, rg.code)
        np.testing.assert_array_equal(np.isfinite(est.root_cam).all(-1), rg.valid)

    def test_chunks_do_not_change_the_result(self, noisy):
        seq = noisy[1]
        a = skeleton_fit_sequence(seq, chunk=None)
        b = skeleton_fit_sequence(seq, chunk=997)
        np.testing.assert_allclose(a.root_cam, b.root_cam, atol=1e-10, equal_nan=True)
        np.testing.assert_array_equal(a.extras["fallback"], b.extras["fallback"])

    def test_too_few_joints_fall_back_to_ray_ground_and_are_counted(self, noisy):
        seq = noisy[0]
        o = seq.observations
        jv = o.joint_valid.copy()
        keep = np.zeros(25, bool)
        keep[[11, 14]] = True                                             # the two ankles only
        jv[:50] &= keep
        thin = seq.model_copy(update={"observations": Observations(
            boxes=o.boxes, keypoints_2d=o.keypoints_2d, pose_3d=o.pose_3d, joint_valid=jv, invalid=o.invalid)})
        est = skeleton_fit_sequence(thin, min_joints=4)
        rg = ray_ground_sequence(thin, foot="pose-band")
        fb = est.extras["fallback"]
        assert fb[:50][rg.valid[:50]].all() and not fb[50:].all()
        np.testing.assert_allclose(est.root_cam[:50][fb[:50]], rg.root_cam[:50][fb[:50]])
        assert np.isnan(est.extras["scale"][:50]).all()

    def test_nan_keypoints_mark_the_player_frame_not_the_clip(self, noisy):
        seq = noisy[1]
        o = seq.observations
        kp = o.keypoints_2d.copy()
        t, n = 10, int(np.flatnonzero(o.present[10])[0])
        kp[t, n, FEET] = np.nan                                           # no foot to stand on
        bad = seq.model_copy(update={"observations": Observations(
            boxes=o.boxes, keypoints_2d=kp, pose_3d=o.pose_3d)})
        est = skeleton_fit_sequence(bad)
        assert est.code[t, n] == Invalid.NO_FOOT and np.isnan(est.root_cam[t, n]).all()
        assert est.valid.sum() == ray_ground_sequence(bad, foot="pose-band").valid.sum() > 1000

    def test_less_error_than_ray_ground_on_noisy_clips(self, noisy):
        """Simulator data: the maximum over noisy foot keypoints puts ray-ground's roots too near the camera."""
        errs = {"ray-ground": [], "skeleton-fit": []}
        for seq in noisy:
            truth = root_of(seq.joints_world_gt)
            z = seq.joints_world_gt[:, :, FEET, 2]
            ok = np.min(np.where(np.isfinite(z), z, np.inf), axis=-1) <= AIRBORNE_M
            for name, est in (("ray-ground", ray_ground_sequence(seq)), ("skeleton-fit", skeleton_fit_sequence(seq))):
                e = np.linalg.norm(_world(seq, est.root_cam) - truth, axis=-1)
                errs[name].append(e[est.valid & ok])
        rg, sf = (np.concatenate(errs[k]) for k in ("ray-ground", "skeleton-fit"))
        assert sf.mean() < 0.85 * rg.mean()


class TestPlugin:
    def test_pipeline_runs_it_and_lists_its_settings(self, noisy):
        res = Pipeline(initializer="skeleton-fit", initializer_config={"iterations": 3}).run(noisy[0])
        assert np.isfinite(res.root_world[res.valid]).all() and res.valid.sum() > 1000
        with pytest.raises(Exception, match="iterations"):
            Pipeline(initializer="skeleton-fit", initializer_config={"iterations": 0})


class TestTrackScale:
    def test_track_median_is_a_windowed_nan_median(self):
        rng = np.random.default_rng(5)
        v = rng.normal(1.0, 0.1, (60, 3))
        v[rng.random((60, 3)) < 0.3] = np.nan
        v[:, 2] = np.nan
        out = track_median(v, 4)
        for t in (0, 3, 30, 59):
            w = v[max(0, t - 4):t + 5, 0]
            assert out[t, 0] == pytest.approx(np.median(w[np.isfinite(w)]))
        assert np.isnan(out[:, 2]).all()

    def test_track_median_equals_nanmedian_everywhere(self):
        rng = np.random.default_rng(6)
        v = rng.normal(1.0, 0.1, (400, 4))
        v[rng.random(v.shape) < 0.4] = np.nan
        v[100:250, 1] = np.nan                                 # a gap longer than the window
        v[7, 3], v[9, 3] = np.inf, -np.inf                     # not finite: missing, as NaN is
        ref = np.full_like(v, np.nan)
        clean = np.where(np.isfinite(v), v, np.nan)
        for t in range(len(v)):
            w = clean[max(0, t - 20):t + 21]
            for n in range(v.shape[1]):
                if np.isfinite(w[:, n]).any():
                    ref[t, n] = np.nanmedian(w[:, n])
        np.testing.assert_array_equal(track_median(v, 20), ref)

    def test_a_lifter_size_error_is_held_along_the_track(self, noisy):
        """A relative pose 8 % too small: the held scale finds it, frame by frame it is noisier."""
        seq = noisy[0]
        o = seq.observations
        small = seq.model_copy(update={"observations": Observations(
            boxes=o.boxes, keypoints_2d=o.keypoints_2d, pose_3d=o.pose_3d / 1.08)})
        held = skeleton_fit_sequence(small)
        free = skeleton_fit_sequence(small, track_scale=False, scale_prior=0.0)
        ok = held.valid & ~held.extras["fallback"] & ~free.extras["fallback"]
        assert abs(np.median(held.extras["scale"][ok]) - 1.08) < 0.03
        def within_track_sd(est):
            sc = np.where(ok, est.extras["scale"], np.nan)
            return np.nanmean([np.nanstd(sc[:, n]) for n in range(sc.shape[1]) if np.isfinite(sc[:, n]).sum() > 20])

        assert within_track_sd(held) < 0.5 * within_track_sd(free)
        truth = root_of(seq.joints_world_gt)
        e = {k: np.linalg.norm(_world(seq, est.root_cam) - truth, axis=-1)[ok].mean()
             for k, est in (("held", held), ("free", free))}
        assert e["held"] < e["free"]
