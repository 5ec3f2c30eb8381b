"""fieldsdk.refiners.keypoint_boxes: boxes read off the observed keypoints (no detector convention)."""

import numpy as np
import pytest

from fieldsdk.core.data import Observations
from fieldsdk.refiners.features import FeatureConfig, sequence_features
from fieldsdk.refiners.keypoint_boxes import KEYPOINT_BOX_WINDOW, keypoint_boxes, with_keypoint_boxes
from fieldsdk.synth import SynthConfig
from fieldsdk.synth.scene import simulate


@pytest.fixture(scope="module")
def clip():
    return simulate(SynthConfig(frames=120), seed=93).sequence


def _obs(kp, boxes):
    T, N = boxes.shape[:2]
    return Observations(boxes=boxes, keypoints_2d=kp, pose_3d=np.zeros((T, N, 25, 3)))


class TestKeypointBoxes:
    def test_smoke_shape_and_presence(self, clip):
        o = clip.observations
        b = keypoint_boxes(o)
        assert b.shape == o.boxes.shape and b.dtype == np.float64
        assert np.array_equal(np.isfinite(b).all(-1), o.present)
        p = o.present
        assert (b[..., 2] > b[..., 0])[p].all() and (b[..., 3] > b[..., 1])[p].all()

    def test_one_frame_is_the_extent_of_the_valid_keypoints(self):
        kp = np.full((1, 1, 25, 2), np.nan)
        kp[0, 0, :3] = [[10.0, 20.0], [30.0, 5.0], [20.0, 40.0]]
        b = keypoint_boxes(_obs(kp, np.array([[[0.0, 0.0, 100.0, 100.0]]])), window=1)
        np.testing.assert_array_equal(b[0, 0], [10.0, 5.0, 30.0, 40.0])

    def test_an_outlier_in_one_frame_is_outvoted_by_the_median(self):
        T = 9
        kp = np.full((T, 1, 25, 2), np.nan)
        kp[:, 0, 0], kp[:, 0, 1] = [100.0, 100.0], [120.0, 180.0]
        kp[4, 0, 2] = [900.0, 150.0]                   # one keypoint far off in the middle frame
        b = keypoint_boxes(_obs(kp, np.tile([[[90.0, 90.0, 130.0, 190.0]]], (T, 1, 1))))
        np.testing.assert_array_equal(b[4, 0], [100.0, 100.0, 120.0, 180.0])
        raw = keypoint_boxes(_obs(kp, np.tile([[[90.0, 90.0, 130.0, 190.0]]], (T, 1, 1))), window=1)
        assert raw[4, 0, 2] == 900.0

    def test_detector_box_where_keypoints_cannot_make_one_and_nan_where_absent(self):
        kp = np.full((3, 1, 25, 2), np.nan)
        kp[1, 0, 0] = [50.0, 50.0]                     # one keypoint: no extent
        boxes = np.array([[[1.0, 2.0, 11.0, 32.0]], [[3.0, 4.0, 13.0, 34.0]], [[np.nan] * 4]])
        b = keypoint_boxes(_obs(kp, boxes))
        np.testing.assert_array_equal(b[:2], boxes[:2])
        assert np.isnan(b[2]).all()

    def test_window_must_be_odd(self, clip):
        with pytest.raises(ValueError, match="odd"):
            keypoint_boxes(clip.observations, window=4)

    def test_median_needs_only_half_a_window_of_context(self, clip):
        o = clip.observations
        whole = keypoint_boxes(o)
        h = KEYPOINT_BOX_WINDOW // 2
        a, z = 30, 70
        part = Observations(boxes=o.boxes[a - h:z + h], keypoints_2d=o.keypoints_2d[a - h:z + h],
                            pose_3d=o.pose_3d[a - h:z + h])
        np.testing.assert_array_equal(keypoint_boxes(part)[h:-h], whole[a:z])

    def test_sequence_keeps_codes_and_arrays(self, clip):
        s = with_keypoint_boxes(clip)
        assert s.observations.keypoints_2d is clip.observations.keypoints_2d
        assert np.array_equal(s.observations.invalid, clip.observations.invalid)
        assert np.array_equal(s.observations.present, clip.observations.present)


class TestFeaturesFromKeypointBoxes:
    def test_the_box_source_decides_the_box_columns(self, clip):
        cfg = FeatureConfig(pitch=False, box_source="keypoints")
        x = sequence_features(clip, cfg)
        same = sequence_features(with_keypoint_boxes(clip), FeatureConfig(pitch=False))
        np.testing.assert_array_equal(np.nan_to_num(x, nan=-9), np.nan_to_num(same, nan=-9))
        detector = sequence_features(clip, FeatureConfig(pitch=False))
        s = cfg.slices()
        assert not np.allclose(np.nan_to_num(x[..., s["box"]]), np.nan_to_num(detector[..., s["box"]]))
        np.testing.assert_array_equal(np.nan_to_num(x[..., s["pose3d"]]), np.nan_to_num(detector[..., s["pose3d"]]))

    def test_shifted_detector_boxes_change_nothing(self, clip):
        o = clip.observations
        b = np.array(o.boxes)
        b[..., 1] -= 0.2 * (b[..., 3] - b[..., 1])    # a detector with headroom
        loose = clip.model_copy(update={"observations": Observations(
            boxes=b, keypoints_2d=o.keypoints_2d, pose_3d=o.pose_3d, joint_valid=o.joint_valid)})
        cfg = FeatureConfig(pitch=False, box_source="keypoints")
        own = np.isclose(keypoint_boxes(loose.observations), keypoint_boxes(o)).all(-1)   # not the detector's fallback
        assert own.mean() > 0.9
        np.testing.assert_array_equal(np.nan_to_num(sequence_features(loose, cfg))[own],
                                      np.nan_to_num(sequence_features(clip, cfg))[own])
