"""The typed data model: every bad input is an InputError naming field, frame and player."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fieldsdk.core.data import (
    CENTRED_TOL, Cameras, Observations, Sequence, pose_root, recentre_pose, strict_values,
)
from fieldsdk.core.errors import BadValueWarning, InputError
from fieldsdk.core.validity import Invalid
from fieldsdk.synth.toy import toy_sequence


@pytest.fixture(scope="module")
def seq() -> Sequence:
    return toy_sequence(frames=6, players=3, seed=1)


def cams_kw(seq: Sequence) -> dict:
    c = seq.cameras
    return dict(K=c.K.copy(), R=c.R.copy(), t=c.t.copy(), dist=c.dist.copy(), image_size=c.image_size)


def obs_kw(seq: Sequence) -> dict:
    o = seq.observations
    return dict(boxes=o.boxes.copy(), keypoints_2d=o.keypoints_2d.copy(), pose_3d=o.pose_3d.copy())


def expect(match: str, fn, *, field=None, frame=None, player=None) -> InputError:
    with pytest.raises(InputError, match=match) as info:
        fn()
    err = info.value
    if field is not None:
        assert err.field == field, str(err)
    assert err.frame == frame, str(err)
    assert err.player == player, str(err)
    return err


# -- cameras ---------------------------------------------------------------------------------
def test_cameras_accept_the_toy(seq):
    c = Cameras(**cams_kw(seq))
    assert c.num_frames == 6
    np.testing.assert_allclose(c.centers[0], [0.0, -75.0, 15.0], atol=1e-9)


@pytest.mark.parametrize("name,shape", [("K", (6, 3, 4)), ("R", (5, 3, 3)), ("t", (6, 2)),
                                        ("dist", (6, 5))])
def test_camera_wrong_shapes(seq, name, shape):
    kw = cams_kw(seq)
    kw[name] = np.zeros(shape)
    err = expect("expected shape", lambda: Cameras(**kw), field=f"cameras.{name}")
    assert str(shape) in str(err)


@pytest.mark.parametrize("name", ["K", "R", "t", "dist"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_camera_non_finite_names_frame(seq, name, bad):
    kw = cams_kw(seq)
    kw[name][4].flat[1] = bad
    expect("finite", lambda: Cameras(**kw), field=f"cameras.{name}", frame=4)


@pytest.mark.parametrize("edit", [
    lambda K: K.__setitem__((0, 0), 0.0),          # fx = 0: singular
    lambda K: K.__setitem__((1, 1), -5.0),         # fy < 0
    lambda K: K.__setitem__((2, 2), 0.0),          # last row not [0, 0, 1]: singular
    lambda K: K.__setitem__((0, 1), 3.0),          # skew: the geometry assumes none
])
def test_camera_K_not_invertible_pinhole(seq, edit):
    kw = cams_kw(seq)
    edit(kw["K"][2])
    expect("K is not an invertible", lambda: Cameras(**kw), field="cameras.K", frame=2)


@pytest.mark.parametrize("edit", [
    lambda R: R * 1.01,                          # scaled
    lambda R: R[[1, 0, 2]],                      # reflection (det -1)
    lambda R: R + 0.01 * np.eye(3)[::-1],        # sheared
])
def test_camera_R_not_a_rotation(seq, edit):
    kw = cams_kw(seq)
    kw["R"][3] = edit(kw["R"][3])
    expect("R is not a rotation", lambda: Cameras(**kw), field="cameras.R", frame=3)


def test_camera_non_numeric(seq):
    kw = cams_kw(seq)
    kw["t"] = [["a", "b", "c"]] * 6
    expect("numeric array", lambda: Cameras(**kw), field="cameras.t")


def test_camera_image_size(seq):
    kw = cams_kw(seq)
    kw["image_size"] = (0, 1080)
    expect("positive image size", lambda: Cameras(**kw), field="cameras.image_size")


# -- observations ----------------------------------------------------------------------------
@pytest.mark.parametrize("name,shape", [("boxes", (6, 3, 5)), ("keypoints_2d", (6, 3, 18, 2)),
                                        ("keypoints_2d", (6, 2, 25, 2)), ("pose_3d", (5, 3, 25, 3))])
def test_observation_wrong_shapes(seq, name, shape):
    kw = obs_kw(seq)
    kw[name] = np.zeros(shape)
    expect("expected shape", lambda: Observations(**kw), field=f"observations.{name}")


def test_observation_zero_frames(seq):
    kw = {k: v[:0] for k, v in obs_kw(seq).items()}
    expect("at least one frame", lambda: Observations(**kw), field="observations.boxes")


def strict(fn):
    def run():
        with strict_values():
            return fn()
    return run


@pytest.mark.parametrize("name", ["boxes", "keypoints_2d", "pose_3d"])
def test_observation_inf_names_frame_and_player_when_strict(seq, name):
    kw = obs_kw(seq)
    kw[name][3, 2].flat[0] = -np.inf
    expect("got inf", strict(lambda: Observations(**kw)), field=f"observations.{name}", frame=3, player=2)


def test_negative_box_size_when_strict(seq):
    kw = obs_kw(seq)
    x1, y1, x2, y2 = kw["boxes"][4, 1]
    kw["boxes"][4, 1] = (x2, y1, x1, y2)
    expect("negative size", strict(lambda: Observations(**kw)), field="observations.boxes", frame=4, player=1)


def test_a_box_without_area_is_bad_not_present(seq):
    """[0, 0, 0, 0] is some trackers' 'no detection': marked bad (counted, warned), or rejected strictly."""
    kw = obs_kw(seq)
    kw["boxes"][5, 0] = 0.0
    kw["boxes"][2, 2, 2] = kw["boxes"][2, 2, 0]
    expect("has no area", strict(lambda: Observations(**kw)), field="observations.boxes", frame=2, player=2)
    obs = Observations(**kw)
    assert obs.invalid[5, 0] == Invalid.BAD_BOX and obs.invalid[2, 2] == Invalid.BAD_BOX
    assert (obs.invalid[np.isfinite(seq.observations.boxes).all(-1)] != 0).sum() == 2


def test_a_duplicated_track_is_answered_once(seq):
    """A tracker that repeats a track (the same box and 2D keypoints in a frame): the later copy is
    DUPLICATE_TRACK there; two players whose boxes coincide but whose keypoints differ are two players."""
    kw = obs_kw(seq)
    for name in ("boxes", "keypoints_2d", "pose_3d"):
        kw[name][3, 2] = kw[name][3, 0]
    kw["boxes"][4, 2] = kw["boxes"][4, 1]                   # the same box, other keypoints
    obs = Observations(**kw)
    assert obs.invalid[3, 2] == Invalid.DUPLICATE_TRACK and obs.invalid[3, 0] == 0
    assert obs.invalid[4, 2] == 0 and obs.invalid[4, 1] == 0
    assert (obs.invalid == Invalid.DUPLICATE_TRACK).sum() == 1
    expect("duplicated track", strict(lambda: Observations(**kw)), field="observations.boxes", frame=3, player=2)


def test_duplicates_among_three_tracks_with_one_box():
    """Three tracks share a box in a frame: a later one is a duplicate of whichever earlier one has
    its keypoints (tracks 0 and 2 here, track 1 between them with other keypoints)."""
    T, N = 4, 5
    rng = np.random.default_rng(0)
    boxes = np.tile([100.0, 100.0, 140.0, 200.0], (T, N, 1)) + rng.uniform(0, 500, (T, N, 1))
    kp = rng.uniform(100, 140, (T, N, 25, 2))
    boxes[2, [0, 1, 2]] = boxes[2, 0]
    kp[2, 2] = kp[2, 0]
    obs = Observations(boxes=boxes, keypoints_2d=kp, pose_3d=rng.normal(0, 0.3, (T, N, 25, 3)))
    assert (obs.invalid == Invalid.DUPLICATE_TRACK).sum() == 1 and obs.invalid[2, 2] == Invalid.DUPLICATE_TRACK


def test_the_duplicate_check_is_not_quadratic_in_the_tracks():
    """The check compared every pair of tracks per frame, (frames, N, N, 4) at a time: a clip of many
    short tracks (5,500 fragments) asked for 56 GiB and 200 tracks cost 1 GB per 2,048 frames."""

    T, N = 20, 2000
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1800, (T, N, 1))
    boxes = np.concatenate((x, x / 2, x + 40, x / 2 + 90), -1)
    kp = np.repeat(boxes[..., None, :2] + 10, 25, axis=2)
    pose = np.zeros((T, N, 25, 3))
    pose[..., 1] = np.linspace(-0.9, 0.9, 25)
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        Observations(boxes=boxes, keypoints_2d=kp, pose_3d=pose)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert peak < 200 * 2**20, peak / 2**20                 # the N x N comparison alone was 320 MB


def test_partly_nan_box_when_strict(seq):
    kw = obs_kw(seq)
    kw["boxes"][5, 0, 2] = np.nan
    expect("partly NaN", strict(lambda: Observations(**kw)), field="observations.boxes", frame=5, player=0)


# -- bad values degrade per player-frame (default) ---------------------------------------------
def _swap_x(box):
    x1, y1, x2, y2 = box
    return (x2, y1, x1, y2)


@pytest.mark.parametrize("name,index,value,code", [
    ("boxes", (3, 2, 0), np.inf, Invalid.BAD_BOX),
    ("boxes", (5, 0, 2), np.nan, Invalid.BAD_BOX),                   # partly NaN
    ("keypoints_2d", (2, 1, 11, 1), -np.inf, Invalid.BAD_KEYPOINTS),
    ("pose_3d", (4, 0, 3, 2), np.inf, Invalid.BAD_POSE_3D),
])
def test_a_bad_value_marks_only_its_player_frame(seq, name, index, value, code):
    kw = obs_kw(seq)
    kw[name][index] = value
    o = Observations(**kw)
    f, p = index[:2]
    expected = np.zeros((6, 3), np.uint8)
    expected[f, p] = code
    np.testing.assert_array_equal(o.invalid, expected)
    assert np.isnan(o.boxes[f, p]).all() and np.isnan(o.keypoints_2d[f, p]).all()
    assert np.isnan(o.pose_3d[f, p]).all() and not o.joint_valid[f, p].any()
    # every other player-frame is untouched
    keep = np.ones((6, 3), bool)
    keep[f, p] = False
    ref = seq.observations
    np.testing.assert_array_equal(o.boxes[keep], ref.boxes[keep])
    np.testing.assert_array_equal(o.joint_valid[keep], ref.joint_valid[keep])
    [(reason, n, err)] = o.bad_values()
    assert (reason, n, err.frame, err.player) == (code, 1, f, p)
    assert err.field == f"observations.{name}"


def test_negative_size_box_is_bad_box_and_counted(seq):
    kw = obs_kw(seq)
    for f, p in ((4, 1), (1, 2), (4, 2)):
        kw["boxes"][f, p] = _swap_x(kw["boxes"][f, p])
    o = Observations(**kw)
    [(reason, n, err)] = o.bad_values()
    assert (reason, n, err.frame, err.player) == (Invalid.BAD_BOX, 3, 1, 2)   # first in (frame, player) order
    assert "negative size" in err.detail
    with pytest.warns(BadValueWarning, match=r"clip\.json, field 'observations.boxes', frame 1, player 2: .*"
                                             r"3 player-frames with a bad value marked invalid \(bad_box\)"):
        o.warn_bad_values("clip.json")


def test_several_reasons_one_warning_each(seq):
    kw = obs_kw(seq)
    kw["boxes"][0, 0, 1] = np.inf
    kw["keypoints_2d"][1, 1, 0, 0] = np.inf
    kw["keypoints_2d"][2, 1, 0, 0] = np.inf
    o = Observations(**kw)
    assert [(r, n) for r, n, _ in o.bad_values()] == [(Invalid.BAD_BOX, 1), (Invalid.BAD_KEYPOINTS, 2)]
    with pytest.warns(BadValueWarning) as record:
        o.warn_bad_values({"boxes": "b.npy", "keypoints_2d": "k.npy"})
    assert [str(w.message).split(":")[0] for w in record] == ["b.npy, frame 0, player 0", "k.npy, frame 1, player 1"]


def test_out_of_range_box_is_bad_box_in_a_sequence(seq):
    kw = obs_kw(seq)
    kw["boxes"][2, 1] = (1e7, 10.0, 1e7 + 50, 90.0)       # far right of the 1920-pixel image
    s = Sequence(name="x", cameras=seq.cameras, observations=Observations(**kw))
    assert s.observations.invalid[2, 1] == Invalid.BAD_BOX and s.observations.invalid.sum() == Invalid.BAD_BOX
    assert "out of range" in s.observations.bad_values()[0][2].detail
    with strict_values():
        expect("out of range", lambda: Sequence(name="x", cameras=seq.cameras, observations=Observations(**obs_kw(seq)
               | {"boxes": kw["boxes"]})), field="observations.boxes", frame=2, player=1)


@pytest.mark.parametrize("field, change, code, words", [
    ("keypoints_2d", lambda a: a.__setitem__((2, 1, 4), (1e7, 1e7)), Invalid.BAD_KEYPOINTS, "keypoint 4 at"),
    ("keypoints_2d", lambda a: a.__setitem__((2, 1, 0, 0), -1e6), Invalid.BAD_KEYPOINTS, "out of range"),
    ("pose_3d", lambda a: a.__setitem__((2, 1), 1e6), Invalid.BAD_POSE_3D, "every joint within 1 cm"),
    ("pose_3d", lambda a: a.__setitem__((2, 1, 7), (40.0, 0.0, 0.0)), Invalid.BAD_POSE_3D, "m from the root"),
])
def test_keypoints_far_outside_the_image_and_poses_of_no_person_are_marked_bad(seq, field, change, code, words):
    kw = obs_kw(seq)
    change(kw[field])
    s = Sequence(name="x", cameras=seq.cameras, observations=Observations(**kw))
    assert s.observations.invalid[2, 1] == code and s.observations.invalid.sum() == code
    assert words in s.observations.bad_values()[0][2].detail
    with strict_values():
        expect(words, lambda: Sequence(name="x", cameras=seq.cameras, observations=Observations(**kw)),
               field=f"observations.{field}", frame=2, player=1)
    # missing values are not bad: a NaN keypoint or an all-NaN pose stays as it was
    kw = obs_kw(seq)
    kw["keypoints_2d"][3, 0, 5] = np.nan
    kw["pose_3d"][4, 2] = np.nan
    assert Sequence(name="x", cameras=seq.cameras, observations=Observations(**kw)).observations.invalid.sum() == 0


def test_slicing_keeps_the_codes(seq):
    kw = obs_kw(seq)
    kw["boxes"][3, 0, 0] = np.inf
    s = Sequence(name="x", cameras=seq.cameras, observations=Observations(**kw))
    part = s.slice(slice(2, 5))
    assert part.observations.invalid[1, 0] == Invalid.BAD_BOX and part.observations.invalid.sum() == Invalid.BAD_BOX


def test_structural_problems_stay_errors_when_lenient(seq):
    kw = obs_kw(seq)
    kw["keypoints_2d"] = kw["keypoints_2d"][:, :2]
    expect("expected shape", lambda: Observations(**kw), field="observations.keypoints_2d")


def test_absent_player_is_all_nan_box(seq):
    kw = obs_kw(seq)
    kw["boxes"][2, 1] = np.nan
    o = Observations(**kw)
    assert not o.present[2, 1] and o.present.sum() == 6 * 3 - 1


def test_joint_valid_flags(seq):
    kw = obs_kw(seq)
    jv = np.ones((6, 3, 25))
    jv[1, 2, 7] = 0.5
    expect("expected true/false", lambda: Observations(**kw, joint_valid=jv),
           field="observations.joint_valid", frame=1, player=2)
    jv[1, 2, 7] = 0
    o = Observations(**kw, joint_valid=jv)
    assert o.joint_valid.dtype == bool and not o.joint_valid[1, 2, 7] and o.joint_valid.sum() == 6 * 3 * 25 - 1
    expect("expected shape", lambda: Observations(**kw, joint_valid=np.ones((6, 3, 24), bool)),
           field="observations.joint_valid")


def test_joint_valid_defaults_to_finite_and_ands_with_it(seq):
    kw = obs_kw(seq)
    kw["keypoints_2d"][0, 0, 11, 1] = np.nan      # half a keypoint missing -> that joint invalid
    o = Observations(**kw)
    assert not o.joint_valid[0, 0, 11] and o.joint_valid.sum() == 6 * 3 * 25 - 1
    o2 = Observations(**kw, joint_valid=np.ones((6, 3, 25), bool))
    np.testing.assert_array_equal(o2.joint_valid, o.joint_valid)


# -- re-centring -----------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(offset=st.tuples(*[st.floats(-50, 50)] * 3))
def test_pose_recentred_on_hip_midpoint_whatever_its_origin(seq, offset):
    kw = obs_kw(seq)
    centred = seq.observations.pose_3d
    kw["pose_3d"] = centred + np.array(offset)
    o = Observations(**kw)
    # an offset under CENTRED_TOL (1 um) counts as centred already and is kept as it is
    np.testing.assert_allclose(pose_root(o.pose_3d), 0.0, atol=CENTRED_TOL + 1e-9)
    np.testing.assert_allclose(o.pose_3d, centred, atol=CENTRED_TOL + 1e-9)


def test_pose_origin_at_the_feet_is_moved_to_the_hips(seq):
    kw = obs_kw(seq)
    feet = kw["pose_3d"] - kw["pose_3d"][:, :, 21:22]     # origin at the left heel (like SAM 3D Body)
    kw["pose_3d"] = feet
    o = Observations(**kw)
    np.testing.assert_allclose(0.5 * (o.pose_3d[..., 9, :] + o.pose_3d[..., 12, :]), 0.0, atol=1e-12)


def test_recentre_falls_back_to_midhip_and_marks_rootless_poses_invalid(seq):
    kw = obs_kw(seq)
    p = kw["pose_3d"] + 2.0
    p[1, 0, 9] = np.nan              # right hip missing: the MidHip joint (8) is the root
    p[2, 1, [8, 9, 12]] = np.nan     # no root at all
    kw["pose_3d"] = p
    o = Observations(**kw)
    np.testing.assert_allclose(o.pose_3d[1, 0, 8], 0.0, atol=1e-12)
    assert np.isnan(o.pose_3d[2, 1]).all() and not o.joint_valid[2, 1].any()


def test_recentre_is_idempotent_and_exact_on_stored_float32(seq):
    stored = seq.observations.pose_3d.astype(np.float32).astype(np.float64)
    assert np.abs(pose_root(stored)).max() <= CENTRED_TOL
    np.testing.assert_array_equal(recentre_pose(stored), stored)        # bit for bit
    once = recentre_pose(stored + 1.0)
    np.testing.assert_array_equal(recentre_pose(once), once)


# -- sequence --------------------------------------------------------------------------------
def test_sequence_frame_mismatch(seq):
    cams = seq.cameras.slice(slice(0, 5))
    with pytest.raises(InputError, match="cameras have 5 frames, observations 6"):
        Sequence(name="x", cameras=cams, observations=seq.observations)


def test_sequence_ground_truth_and_ids(seq):
    with pytest.raises(InputError, match="expected shape") as info:
        Sequence(name="x", cameras=seq.cameras, observations=seq.observations,
                 joints_world_gt=np.zeros((6, 2, 25, 3)))
    assert info.value.field == "joints_world_gt"
    gt = seq.joints_world_gt.copy()
    gt[2, 1, 0, 0] = np.inf
    expect("got inf", lambda: Sequence(name="x", cameras=seq.cameras, observations=seq.observations,
                                       joints_world_gt=gt), field="joints_world_gt", frame=2, player=1)
    with pytest.raises(InputError, match="2 ids for 3 player tracks"):
        Sequence(name="x", cameras=seq.cameras, observations=seq.observations, player_ids=["a", "b"])


@pytest.mark.parametrize("name", ["", "a/b", "..", "x\\y"])
def test_sequence_name_names_files(seq, name):
    with pytest.raises(InputError, match="sequence name"):
        Sequence(name=name, cameras=seq.cameras, observations=seq.observations)


def test_slice_keeps_everything(seq):
    s = seq.slice(slice(2, 5))
    assert s.num_frames == 3 and s.num_players == 3
    np.testing.assert_array_equal(s.observations.pose_3d, seq.observations.pose_3d[2:5])
    np.testing.assert_array_equal(s.joints_world_gt, seq.joints_world_gt[2:5])


def test_error_message_is_one_line_with_location():
    err = InputError("expected x", file="a.json", field="cameras.K", frame=3, player=2)
    assert str(err) == "a.json, field 'cameras.K', frame 3, player 2: expected x"
    assert "\n" not in str(err)
    assert str(err.at("b.json")) == str(err)                 # an existing location is kept
    assert InputError("bad", field="f").at("c.json").file == "c.json"


def test_error_survives_pickling():
    import pickle

    err = pickle.loads(pickle.dumps(InputError("bad", file="f.npy", field="boxes", frame=1, player=0)))
    assert (err.detail, err.file, err.field, err.frame, err.player) == ("bad", "f.npy", "boxes", 1, 0)
    assert str(err) == "f.npy, field 'boxes', frame 1, player 0: bad"


any_arrays = st.one_of(
    hnp.arrays(st.sampled_from([np.float64, np.float32, np.int16, np.bool_, np.complex64]),
               hnp.array_shapes(min_dims=0, max_dims=4, max_side=4),
               elements=None),
    st.lists(st.one_of(st.floats(), st.none(), st.text(max_size=2)), max_size=4),
    st.none(), st.text(max_size=3), st.integers())


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_property_constructors_raise_only_input_errors(seq, data):
    """Any value for any array field either validates or is an InputError naming a field."""
    which = data.draw(st.sampled_from(["K", "R", "t", "dist", "boxes", "keypoints_2d", "pose_3d", "joint_valid"]))
    value = data.draw(any_arrays)
    try:
        if which in ("K", "R", "t", "dist"):
            Cameras(**{**cams_kw(seq), which: value})
        else:
            Observations(**{**obs_kw(seq), which: value})
    except InputError as exc:
        # the replaced field is named, as the field or as the one whose shape the others must match
        assert exc.field and (exc.field.endswith(which) or f".{which} has" in str(exc)) and "\n" not in str(exc)


def test_sequence_accepts_lists_and_checks_pitch_points(seq):
    s = Sequence(name="x", cameras=seq.cameras, observations=seq.observations,
                 joints_world_gt=seq.joints_world_gt.tolist(), pitch_points=[[0, 0, 0], [1, 2, 0]])
    assert s.joints_world_gt.dtype == np.float64 and s.pitch_points.shape == (2, 3)
    expect("finite points", lambda: Sequence(name="x", cameras=seq.cameras, observations=seq.observations,
                                            pitch_points=[[0, 0, 0], [np.nan, 2, 0]]), field="pitch_points")


def test_complex_values_are_refused(seq):
    kw = cams_kw(seq)
    kw["t"] = kw["t"].astype(np.complex128)
    expect("real numbers", lambda: Cameras(**kw), field="cameras.t")


@pytest.mark.parametrize("name", ["K", "R", "t", "dist"])
def test_the_camera_array_with_the_odd_frame_count_is_the_one_named(seq, name):
    kw = cams_kw(seq)
    kw[name] = kw[name][:4]
    expect("expected shape \\(T=6, .*as the other camera arrays have, got \\(4, ", lambda: Cameras(**kw),
           field=f"cameras.{name}")
