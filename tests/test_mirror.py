"""The mirror image of a clip (fieldsdk.core.mirror) and mirror test-time augmentation of the refiners."""

import cv2
import numpy as np
import pytest

from fieldsdk import Pipeline
from fieldsdk.core.joints import FOOT_JOINTS, NUM_JOINTS
from fieldsdk.core.mirror import FLIP_X, MIRROR_JOINTS, mirror_cameras, mirror_points, mirror_sequence
from fieldsdk.initializers import ray_ground_sequence
from fieldsdk.refiners.model import mirror_root_estimate
from fieldsdk.refiners.weights import default_weights_path, load_model

from refiner_data import noisy_toy


@pytest.fixture(scope="module")
def seq():
    return noisy_toy(11, frames=90, players=4)


class TestMirrorSequence:
    def test_joint_map_is_an_involution_that_swaps_sides(self):
        assert sorted(MIRROR_JOINTS) == list(range(NUM_JOINTS))
        np.testing.assert_array_equal(MIRROR_JOINTS[MIRROR_JOINTS], np.arange(NUM_JOINTS))
        assert MIRROR_JOINTS[2] == 5 and MIRROR_JOINTS[11] == 14 and MIRROR_JOINTS[24] == 21   # shoulders, ankles, heels
        assert [MIRROR_JOINTS[j] for j in (0, 1, 8)] == [0, 1, 8]

    def test_twice_is_the_identity(self, seq):
        back = mirror_sequence(mirror_sequence(seq))
        for name in ("boxes", "keypoints_2d", "pose_3d", "joint_valid", "invalid"):
            np.testing.assert_allclose(getattr(back.observations, name), getattr(seq.observations, name),
                                       atol=1e-9, equal_nan=True)
        for name in ("K", "R", "t", "dist"):
            np.testing.assert_allclose(getattr(back.cameras, name), getattr(seq.cameras, name), atol=1e-12)
        np.testing.assert_allclose(back.joints_world_gt, seq.joints_world_gt, equal_nan=True)

    def test_cameras_stay_rotations_with_the_same_centre_height(self, seq):
        m = mirror_cameras(seq.cameras)                     # validated: det +1, orthonormal
        np.testing.assert_allclose(np.linalg.det(m.R), 1.0)
        np.testing.assert_allclose(m.centers, seq.cameras.centers * FLIP_X, atol=1e-9)

    def test_mirrored_world_projects_to_the_flipped_image_opencv(self, seq):
        """The mirrored ground-truth joints through the mirrored camera (cv2.projectPoints, with
        distortion) land at u' = 2 cx - u of the original projection, left and right swapped."""
        c, m = seq.cameras, mirror_sequence(seq)
        X = seq.joints_world_gt[5, 1]                                  # (25, 3) one player
        Xm = m.joints_world_gt[5, 1]
        def project(cams, pts):
            uv, _ = cv2.projectPoints(np.ascontiguousarray(pts, dtype=np.float64).reshape(-1, 1, 3),
                                      cv2.Rodrigues(cams.R[5])[0], cams.t[5], cams.K[5],
                                      np.r_[cams.dist[5], 0, 0, 0])
            return uv[:, 0]
        uv, uvm = project(c, X), project(m.cameras, Xm)
        want = uv[MIRROR_JOINTS].copy()
        want[:, 0] = 2 * c.K[5, 0, 2] - want[:, 0]
        np.testing.assert_allclose(uvm, want, atol=1e-6)

    def test_ray_ground_is_equivariant(self, seq):
        a = ray_ground_sequence(seq)
        b = ray_ground_sequence(mirror_sequence(seq))
        np.testing.assert_array_equal(a.code, b.code)
        np.testing.assert_allclose(mirror_points(b.root_cam), a.root_cam, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(mirror_points(b.extras["ground_cam"]), a.extras["ground_cam"], atol=1e-9,
                                   equal_nan=True)
        np.testing.assert_array_equal(MIRROR_JOINTS[b.extras["foot_joint"]][a.valid], a.extras["foot_joint"][a.valid])


class TestMirrorAugmentation:
    def test_the_averaged_refiner_is_exactly_equivariant(self, seq):
        """f(x) = (g(x) + M g(M x)) / 2 gives f(M x) = M f(x) for any network g: checks that the
        clip's and the initial root's mirrors are consistent involutions."""
        model = load_model(default_weights_path("tcn"))
        init = ray_ground_sequence(seq)
        a = model.refine(seq, init, mirror=True)
        b = model.refine(mirror_sequence(seq), mirror_root_estimate(init), mirror=True)
        np.testing.assert_array_equal(a.code, b.code)
        np.testing.assert_allclose(mirror_points(b.root_cam), a.root_cam, atol=1e-5, equal_nan=True)
        plain = model.refine(seq, init)
        assert not np.allclose(plain.root_cam, a.root_cam, equal_nan=True)       # the mirror pass did something

    def test_on_by_default_with_the_exact_windowing_only(self):
        assert Pipeline(refiner="tcn").refiner_stage.mirror
        assert not Pipeline(refiner="tcn", refiner_config={"windowing": "full"}).refiner_stage.mirror
        assert not Pipeline(refiner="tcn", refiner_config={"windowing": "stride"}).refiner_stage.mirror
        assert Pipeline(refiner="tcn", refiner_config={"windowing": "full", "mirror": "true"}).refiner_stage.mirror
        assert not Pipeline(refiner="mlp", refiner_config={"mirror": False}).refiner_stage.mirror

    def test_pipeline_option_and_its_progress(self, seq):
        plain = Pipeline(refiner="tcn", refiner_config={"mirror": False}, smoother="none").run(seq)
        calls = []
        pipe = Pipeline(refiner="tcn", refiner_config={"mirror": True}, smoother="none")
        mirrored = pipe.run(seq, progress=lambda d, t: calls.append((d, t)))
        np.testing.assert_array_equal(plain.valid, mirrored.valid)
        diff = np.nanmax(np.abs(plain.root_cam - mirrored.root_cam))
        assert 0 < diff < 1.0                                        # two estimates of the same roots
        T = seq.num_frames                                           # one batch per pass here: half, then all
        assert calls[-2:] == [(T // 2, T), (T, T)]


def test_benchmark_script_runs(tmp_path, capsys):
    """benchmarks/bench_mirror.py stays runnable (two toy clips, the mlp; numbers not checked)."""
    from bench_module import load_benchmark
    from refiner_data import write_data_root

    root = write_data_root(tmp_path / "data", sizes=(("test", 2),))
    load_benchmark("bench_mirror").main(["mlp", str(root / "test")])
    out = capsys.readouterr().out
    assert "with mirror" in out and out.count(str(root / "test")) == 2          # alone and + rts


def test_the_mirror_pass_mirrors_the_clips_own_ground_hits_where_feet_tie(seq):
    """Two feet at the same image height (quantised keypoints do that): ray-ground takes the first,
    which is another joint in the mirror image. Given an initial root without ground hits (another
    initializer's, or a stage that drops extras), the mirror pass still sees the mirror of this
    clip's hits, as it does when the initializer passed them: the same answer either way."""
    from fieldsdk.core.data import Observations, Sequence
    from fieldsdk.stages import RootEstimate

    o = seq.observations
    kp = o.keypoints_2d.copy()
    low = np.fmax.reduce(kp[:, :, list(FOOT_JOINTS), 1], axis=-1) + 3.0       # NaN where no foot
    kp[:, :, 11, 1] = kp[:, :, 14, 1] = low          # both ankles lowest, at the same height
    kp[:, :, 14, 0] = kp[:, :, 11, 0] + 12.0
    tied = Sequence(name="tied", fps=seq.fps, cameras=seq.cameras,
                    observations=Observations(boxes=o.boxes, keypoints_2d=kp, pose_3d=o.pose_3d))
    a, b = ray_ground_sequence(tied), ray_ground_sequence(mirror_sequence(tied))
    assert (MIRROR_JOINTS[b.extras["foot_joint"]] != a.extras["foot_joint"])[a.valid].all()   # every tie breaks apart
    model = load_model(default_weights_path("tcn"))
    given = model.refine(tied, a, mirror=True)
    bare = model.refine(tied, RootEstimate(a.root_cam, a.code), mirror=True)
    np.testing.assert_allclose(bare.root_cam, given.root_cam, atol=1e-6, equal_nan=True)
