"""ray-ground's ``foot`` setting: the paper's lowest keypoint in the image, or the foot the 3D pose puts lowest."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fieldsdk import InitializerMismatchWarning, Pipeline, PluginError
from fieldsdk.core.joints import FOOT_JOINTS, root_of
from fieldsdk.initializers.common import feet_valid_lowest_by_pose, with_observation_codes
from fieldsdk.initializers.ray_ground import ray_ground_sequence
from fieldsdk.synth import SynthConfig, generate_sequence
from fieldsdk.synth.config import NoiseConfig

FEET = np.asarray(FOOT_JOINTS)


@pytest.fixture(scope="module")
def exact():
    return generate_sequence(SynthConfig(frames=120, noise=NoiseConfig(enabled=False)), seed=4, name="exact")


@pytest.fixture(scope="module")
def noisy():
    return [generate_sequence(SynthConfig(frames=150), seed=s, name=f"n{s}") for s in (11, 12)]


def _true_lowest_foot(seq):
    z = seq.joints_world_gt[:, :, FEET, 2]
    return FEET[np.argmin(np.where(np.isfinite(z), z, np.inf), axis=-1)]


class TestLowestByPose:
    def test_exact_pose_picks_the_truly_lowest_foot(self, exact):
        o = exact.observations
        valid = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, exact.cameras.R, exact.cameras.t)
        feet_left = valid[:, :, FEET]
        assert (feet_left.sum(-1) <= 1).all()
        has = feet_left.any(-1)
        truth = _true_lowest_foot(exact)
        ok = has & o.joint_valid[np.arange(o.shape[0])[:, None], np.arange(o.shape[1])[None, :], truth]
        picked = FEET[np.argmax(feet_left, axis=-1)]
        z = exact.joints_world_gt[..., 2]
        rows = np.nonzero(ok)
        z_picked, z_true = z[rows + (picked[ok],)], z[rows + (truth[ok],)]
        # the truly lowest foot, or one as low (heel and toes flat on the pitch tie within millimetres)
        assert ok.sum() > 500 and (np.abs(z_picked - z_true) < 0.005).mean() > 0.99
        # joints other than the feet are untouched, and rows without a valid foot stay without one
        others = np.setdiff1d(np.arange(25), FEET)
        np.testing.assert_array_equal(valid[:, :, others], o.joint_valid[:, :, others])
        np.testing.assert_array_equal(has, o.joint_valid[:, :, FEET].any(-1))

    def test_an_invalid_lowest_foot_gives_way_to_the_next(self, exact):
        o = exact.observations
        first = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, exact.cameras.R, exact.cameras.t)
        jv = o.joint_valid & ~(first & np.isin(np.arange(25), FEET))      # the chosen feet made invalid
        second = feet_valid_lowest_by_pose(jv, o.pose_3d, exact.cameras.R, exact.cameras.t)
        assert not (second & first)[:, :, FEET].any()
        rows = jv[:, :, FEET].any(-1)
        assert rows.any() and (second[:, :, FEET].sum(-1) == rows).all()

    def test_upside_down_world_gives_the_same_choice(self, exact):
        """A world whose z points down (camera centre below z = 0 in its numbers) picks the same foot."""
        o, c = exact.observations, exact.cameras
        flip = np.diag([1.0, -1.0, -1.0])                      # world (x, y, z) -> (x, -y, -z): a rotation
        R2 = c.R @ flip
        a = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, c.R, c.t)
        b = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, R2, c.t)
        np.testing.assert_array_equal(a, b)


class TestRayGroundFoot:
    def test_image_is_the_default_and_pose_chooses_by_the_pose(self, noisy):
        seq = noisy[0]
        a, b = ray_ground_sequence(seq), ray_ground_sequence(seq, foot="image")
        np.testing.assert_array_equal(a.root_cam, b.root_cam)
        p = ray_ground_sequence(seq, foot="pose")
        o = seq.observations
        valid = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, seq.cameras.R, seq.cameras.t)
        ok = p.code == 0
        chosen = p.extras["foot_joint"][ok]
        assert valid[ok][np.arange(ok.sum()), chosen].all()
        assert (chosen != a.extras["foot_joint"][ok]).mean() > 0.1
        np.testing.assert_array_equal(ok, a.code == 0)          # the same player-frames are valid

    def test_pose_rule_removes_the_noise_bias_toward_the_camera(self, noisy):
        """The lowest of noisy image keypoints sits low, so the image rule's roots come out too near."""
        bias = {}
        for rule in ("image", "pose"):
            errs = []
            for seq in noisy:
                est = ray_ground_sequence(seq, foot=rule)
                gt_w = root_of(seq.joints_world_gt)
                c = seq.cameras
                gt_cam = np.einsum("tij,tnj->tni", c.R, gt_w) + c.t[:, None, :]
                ok = (est.code == 0) & np.isfinite(gt_cam).all(-1)
                errs.append((est.root_cam[..., 2] - gt_cam[..., 2])[ok])
            bias[rule] = float(np.mean(np.concatenate(errs)))
        assert bias["image"] < -0.05 and bias["pose"] > bias["image"] + 0.08, bias

    def test_the_plugin_offers_the_rules_and_band_of_the_geometry(self):
        """The plugin's config is torch-free, so it spells the rules and the band out: the same ones."""
        from typing import get_args

        from fieldsdk.initializers.ray_ground import FOOT_BAND_M, FOOT_RULES
        from fieldsdk_plugins.initializers import RayGroundConfig

        assert get_args(RayGroundConfig.model_fields["foot"].annotation) == FOOT_RULES
        assert RayGroundConfig().foot_band_m == FOOT_BAND_M

    def test_bad_rule_is_refused(self, noisy):
        with pytest.raises(ValueError, match="image, pose"):
            ray_ground_sequence(noisy[0], foot="toe")
        with pytest.raises(PluginError, match="foot"):
            Pipeline(initializer="ray-ground", initializer_config={"foot": "toe"})


class TestTrainedInitializerSettings:
    def test_a_refiner_trained_on_the_image_rule_warns_after_the_pose_rule(self, noisy):
        seq = noisy[0].slice(slice(0, 60))
        with warnings.catch_warnings():
            warnings.simplefilter("error", InitializerMismatchWarning)
            Pipeline(initializer="ray-ground", refiner="tcn").process(seq)
        with pytest.warns(InitializerMismatchWarning, match="foot=pose"):
            Pipeline(initializer="ray-ground", initializer_config={"foot": "pose"}, refiner="tcn").process(seq)

    def test_a_band_the_rule_does_not_read_does_not_warn(self, noisy):
        seq = noisy[0].slice(slice(0, 60))
        with warnings.catch_warnings():
            warnings.simplefilter("error", InitializerMismatchWarning)
            Pipeline(initializer="ray-ground", initializer_config={"foot_band_m": 0.1}, refiner="tcn").process(seq)
        with pytest.warns(InitializerMismatchWarning, match="foot=pose-band, foot_band_m=0.1"):
            Pipeline(initializer="ray-ground", initializer_config={"foot": "pose-band", "foot_band_m": 0.1},
                     refiner="tcn").process(seq)


class TestPoseBand:
    def test_band_keeps_the_feet_near_the_lowest_and_the_image_picks_among_them(self, noisy):
        seq = noisy[0]
        o, c = seq.observations, seq.cameras
        one = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, c.R, c.t)
        band = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, c.R, c.t, band=0.03)
        wide = feet_valid_lowest_by_pose(o.joint_valid, o.pose_3d, c.R, c.t, band=10.0)
        np.testing.assert_array_equal(wide, o.joint_valid)               # a wide band keeps every valid foot
        assert not (one & ~band).any() and not (band & ~o.joint_valid).any()    # lowest <= band <= all
        n = band[:, :, FEET].sum(-1)
        assert (n[o.joint_valid[:, :, FEET].any(-1)] >= 1).all() and (n > 1).any()
        est = ray_ground_sequence(seq, foot="pose-band", foot_band_m=0.03)
        ok = est.code == 0
        assert band[ok][np.arange(ok.sum()), est.extras["foot_joint"][ok]].all()
        # the lowest in the image among the kept feet: the image rule on the banded flags
        v = np.where(band[:, :, FEET], o.keypoints_2d[:, :, FEET, 1], -np.inf)
        np.testing.assert_array_equal(est.extras["foot_joint"][ok], FEET[np.argmax(v, axis=-1)][ok])

    def test_plugin_passes_the_band(self, noisy):
        seq = noisy[1].slice(slice(0, 40))
        a = Pipeline(initializer="ray-ground", initializer_config={"foot": "pose-band", "foot_band_m": 0.03}).process(seq)
        b = Pipeline(initializer="ray-ground", initializer_config={"foot": "pose-band", "foot_band_m": 0.5}).process(seq)
        assert not np.allclose(a.joints_world, b.joints_world, equal_nan=True)
        with pytest.raises(PluginError, match="foot_band_m"):
            Pipeline(initializer="ray-ground", initializer_config={"foot": "pose-band", "foot_band_m": -1})


class TestTorchForm:
    """The batched torch ``ray_ground`` takes the same foot rules as the numpy initializer."""

    @staticmethod
    def _torch(seq, **kw):
        import torch

        from fieldsdk.initializers.ray_ground import ray_ground

        o, c = seq.observations, seq.cameras
        args = (torch.as_tensor(a) for a in (o.keypoints_2d, o.joint_valid, o.pose_3d, c.K, c.R, c.t, c.dist,
                                             o.present))
        return ray_ground(*args, **kw)

    @pytest.mark.parametrize("rule", ["pose", "pose-band"])
    def test_equals_the_numpy_form(self, noisy, rule):
        seq = noisy[0]
        root, ground, joint, code = self._torch(seq, foot=rule, foot_band_m=0.03)
        est = ray_ground_sequence(seq, chunk=997, foot=rule, foot_band_m=0.03)
        # the sequence form puts the observation's own codes (a player without a 3D pose) first
        np.testing.assert_array_equal(est.code, with_observation_codes(seq, code.numpy()))
        ok = est.code == 0
        np.testing.assert_array_equal(est.extras["foot_joint"][ok], joint.numpy()[ok])
        np.testing.assert_allclose(est.root_cam, root.numpy(), rtol=1e-12, atol=1e-12, equal_nan=True)
        image = self._torch(seq)[2].numpy()
        assert (image[ok] != joint.numpy()[ok]).any()                 # the rules do choose differently

    def test_bad_rule_is_refused(self, noisy):
        with pytest.raises(ValueError, match="image, pose"):
            self._torch(noisy[0].slice(slice(0, 5)), foot="toe")

    def test_gradcheck_through_the_chosen_keypoint_and_offset(self, noisy):
        import torch
        from torch.autograd import gradcheck

        from fieldsdk.initializers.ray_ground import ray_ground

        seq = noisy[1].slice(slice(0, 3))
        o, c = seq.observations, seq.cameras
        kp, pose = (torch.tensor(np.nan_to_num(a), dtype=torch.float64, requires_grad=True)
                    for a in (o.keypoints_2d, o.pose_3d))
        rest = [torch.as_tensor(a) for a in (c.K, c.R, c.t, c.dist, o.present)]
        jv = torch.as_tensor(o.joint_valid)

        def f(k, p):
            root = ray_ground(k, jv, p, *rest[:4], rest[4], foot="pose")[0]
            return torch.nan_to_num(root)

        assert gradcheck(f, (kp, pose), eps=1e-6, atol=1e-5)


@pytest.fixture(scope="module")
def pose_weights(tmp_path_factory):
    """The shipped TCN's weights, their spec saying they were trained after ``foot=pose``."""
    from fieldsdk.refiners.weights import default_weights_path, load_model, save_model

    model = load_model(default_weights_path("tcn"), arch="tcn")
    model.spec = model.spec.model_copy(update={"initializer_config": {"foot": "pose"}})
    return save_model(tmp_path_factory.mktemp("w") / "tcn_pose.safetensors", model)


class TestInitializerFollowsTheRefiner:
    """Settings the caller leaves unset take the values the refiner's weights were trained with."""

    def test_unset_settings_follow_and_given_ones_win(self, noisy, pose_weights):
        seq = noisy[0].slice(slice(0, 60))
        pipe = Pipeline(initializer="ray-ground", refiner="tcn", refiner_config={"weights": str(pose_weights)})
        assert pipe.initializer_stage.config.foot == "pose"
        with warnings.catch_warnings():
            warnings.simplefilter("error", InitializerMismatchWarning)
            res = pipe.process(seq)
        assert res.metadata["initializer"]["config"]["foot"] == "pose"
        expected = ray_ground_sequence(seq, foot="pose")
        ok = expected.code == 0
        np.testing.assert_array_equal(res.root_init_cam[ok], expected.root_cam[ok])
        given = Pipeline(initializer="ray-ground", initializer_config={"foot": "image"}, refiner="tcn",
                         refiner_config={"weights": str(pose_weights)})
        assert given.initializer_stage.config.foot == "image"
        with pytest.warns(InitializerMismatchWarning, match="foot=image"):
            given.process(seq)

    def test_shipped_weights_keep_the_paper_rule(self):
        assert Pipeline(initializer="ray-ground", refiner="tcn").initializer_stage.config.foot == "image"
        assert Pipeline(initializer="box-height", refiner="tcn").initializer_stage.config.reference == "keypoints"


@pytest.fixture(scope="module")
def fit_weights(tmp_path_factory):
    """The shipped TCN's weights, their spec saying they were trained after ``skeleton-fit``."""
    from fieldsdk.refiners.weights import default_weights_path, load_model, save_model

    model = load_model(default_weights_path("tcn"), arch="tcn")
    model.spec = model.spec.model_copy(update={"initializer": "skeleton-fit",
                                               "initializer_config": {"iterations": 3}})
    return save_model(tmp_path_factory.mktemp("w") / "tcn_fit.safetensors", model)


class TestInitializerNameFollowsTheRefiner:
    """With no initializer chosen, the pipeline runs the one the refiner's weights were trained after."""

    def test_unchosen_initializer_follows_the_weights(self, noisy, fit_weights):
        seq = noisy[0].slice(slice(0, 60))
        pipe = Pipeline(refiner="tcn", refiner_config={"weights": str(fit_weights)})
        assert pipe.initializer_stage.name == "skeleton-fit" and pipe.initializer == "skeleton-fit"
        assert pipe.initializer_stage.config.iterations == 3
        with warnings.catch_warnings():
            warnings.simplefilter("error", InitializerMismatchWarning)
            res = pipe.process(seq)
        assert res.metadata["initializer"]["name"] == "skeleton-fit"

    def test_a_chosen_initializer_or_settings_win_and_warn(self, noisy, fit_weights):
        seq = noisy[0].slice(slice(0, 60))
        chosen = Pipeline(initializer="ray-ground", refiner="tcn", refiner_config={"weights": str(fit_weights)})
        assert chosen.initializer_stage.name == "ray-ground"
        with pytest.warns(InitializerMismatchWarning, match="trained on 'skeleton-fit'"):
            chosen.process(seq)
        settings = Pipeline(initializer_config={"foot": "pose"}, refiner="tcn",
                            refiner_config={"weights": str(fit_weights)})
        assert settings.initializer_stage.name == "ray-ground"          # settings given: for the default

    def test_shipped_and_geometry_pipelines_keep_ray_ground(self):
        assert Pipeline(refiner="tcn").initializer_stage.name == "ray-ground"
        assert Pipeline(refiner="none").initializer_stage.name == "ray-ground"

    def test_cli_run_and_evaluate_follow_unless_told(self, tmp_path, fit_weights):
        from click.testing import CliRunner

        from fieldsdk.cli import cli as main
        from fieldsdk.io.videojson import write_video_json

        seq = generate_sequence(SynthConfig(frames=60), seed=3, name="clip")
        clip = tmp_path / "clip.video.json"
        write_video_json(seq, clip)
        r = CliRunner().invoke(main, ["run", str(clip), "-r", "tcn", "-R", f"weights={fit_weights}",
                                      "-o", str(tmp_path / "a.npz"), "-q"])
        assert r.exit_code == 0, r.output
        from fieldsdk.io.outputs import read_result_metadata
        assert read_result_metadata(tmp_path / "a.npz")["initializer"]["name"] == "skeleton-fit"
        r = CliRunner().invoke(main, ["evaluate", str(clip), "-r", "none", "-r", f"fit=tcn:{fit_weights}",
                                      "--format", "json", "--n-boot", "20", "-q"])
        assert r.exit_code == 0, r.output
        assert "skeleton-fit" in r.output and "ray-ground" in r.output
