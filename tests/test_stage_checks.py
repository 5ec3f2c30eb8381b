"""What a stage returns is checked, a failing plugin is named, and the pipeline keeps the codes
it is owed (ABSENT where there is no box, the refiner's rejections through any smoother), and
the calibration source runs for an in-memory sequence as for a file."""

from __future__ import annotations

import types

import numpy as np
import pytest

from fieldsdk import Initializer, Pipeline, Refiner, hookimpl
from fieldsdk.core.cameras import Cameras
from fieldsdk.core.errors import InputError, PluginError
from fieldsdk.core.validity import Invalid
from fieldsdk.registry import get_registry, reset_registry
from fieldsdk.stages import CalibrationSource, RootEstimate, Smoother
from fieldsdk.synth.toy import toy_sequence

T, N = 12, 3


@pytest.fixture()
def seq():
    return toy_sequence(frames=T, players=N, seed=1)


@pytest.fixture()
def plugin():
    """Register test stages (package 'tests-plugin') in the global registry, reset after."""
    def add(**classes):
        mod = types.ModuleType("stage_checks_plugin")
        for hook, cls in classes.items():
            @hookimpl
            def register(register, _cls=cls):
                register(_cls)
            register.__module__ = mod.__name__
            setattr(mod, f"register_{hook}", register)
        get_registry().add_plugin(mod, name="stage-checks", package="tests-plugin")
    reset_registry()
    yield add
    reset_registry()


def _init_returning(value):
    class Returning(Initializer):
        """Returns what the test says."""

        name = "returning"

        def initialize(self, sequence):
            return value(sequence) if callable(value) else value
    return Returning


def _ray_ground(sequence):
    return Pipeline().initializer_stage.initialize(sequence)


@pytest.mark.parametrize("make,expected", [
    (lambda s: None, "returned None; expected a fieldsdk.stages.RootEstimate"),
    (lambda s: (1, 2), "returned a tuple"),
    (lambda s: RootEstimate(np.zeros((T, N, 2)), np.zeros((T, N), np.uint8)),
     f"returned root_cam of shape ({T}, {N}, 2); expected ({T}, {N}, 3)"),
    (lambda s: RootEstimate(np.zeros((N, T, 3)), np.zeros((T, N), np.uint8)), "root_cam of shape"),
    (lambda s: RootEstimate(np.zeros((T, N, 3)), np.zeros(T, np.uint8)), f"code of shape ({T},)"),
    (lambda s: RootEstimate(np.zeros((T, N, 3)).tolist(), np.zeros((T, N), np.uint8)),
     "root_cam that is a list; expected a numpy array"),
    (lambda s: RootEstimate(np.zeros((T, N, 3)), np.full((T, N), 0.0)), "code of dtype float64"),
    (lambda s: RootEstimate(np.zeros((T, N, 3)), np.zeros((T, N), bool)), "True would read as ABSENT"),
    (lambda s: RootEstimate(np.zeros((T, N, 3)), np.full((T, N), 99)), "returned code 99 at frame 0, player 0"),
    (lambda s: RootEstimate(np.zeros((T, N, 3)), np.full((T, N), -1)), "returned code -1 at frame 0"),
])
def test_a_malformed_estimate_is_one_error_naming_the_plugin(plugin, seq, make, expected):
    plugin(initializers=_init_returning(make))
    with pytest.raises(PluginError) as e:
        Pipeline(initializer="returning").run(seq)
    msg = str(e.value)
    assert "initializer 'returning' (package tests-plugin)" in msg and expected in msg, msg
    assert "\n" not in msg


def test_wide_integer_codes_are_read_as_reasons(plugin, seq):
    def wide(s):
        est = _ray_ground(s)
        return RootEstimate(est.root_cam, est.code.astype(np.int64), est.extras)
    plugin(initializers=_init_returning(wide))
    a = Pipeline(initializer="returning").run(seq)
    b = Pipeline().run(seq)
    np.testing.assert_array_equal(a.invalid_reason, b.invalid_reason)
    np.testing.assert_array_equal(a.joints_world, b.joints_world)


def test_a_plugin_that_raises_is_named_and_its_error_chained(plugin, seq):
    def boom(s):
        raise ZeroDivisionError("division by zero")
    plugin(initializers=_init_returning(boom))
    with pytest.raises(PluginError, match=r"initializer 'returning' \(package tests-plugin\) failed on sequence "
                                          r"'toy': ZeroDivisionError: division by zero") as e:
        Pipeline(initializer="returning").run(seq)
    assert isinstance(e.value.__cause__, ZeroDivisionError)


def test_a_builtin_stage_error_is_not_rewrapped(monkeypatch, seq):
    pipe = Pipeline()

    def broken(sequence):
        raise KeyError("internal")
    monkeypatch.setattr(pipe.initializer_stage, "initialize", broken)
    with pytest.raises(KeyError):
        pipe.run(seq)


def test_a_valid_non_finite_initial_root_is_non_finite_not_the_refiners_fault(plugin, seq):
    def nan_at(s):
        est = _ray_ground(s)
        root, code = est.root_cam.copy(), est.code.copy()
        f, p = np.argwhere(code == 0)[0]
        root[f, p] = np.nan
        code[f, p] = 0
        return RootEstimate(root, code)
    plugin(initializers=_init_returning(nan_at))
    res = Pipeline(initializer="returning", refiner="none", smoother="none").run(seq)
    ref = Pipeline(refiner="none", smoother="none").run(seq)
    f, p = np.argwhere(ref.valid)[0]
    assert res.invalid_reason[f, p] == Invalid.NON_FINITE and not res.valid[f, p]


def test_no_box_is_absent_whatever_the_initializer_says(plugin, seq):
    from fieldsdk.core.data import Observations

    boxes = seq.observations.boxes.copy()
    boxes[2:5, 1] = np.nan                           # player 1 out of view
    o = Observations(boxes=boxes, keypoints_2d=seq.observations.keypoints_2d, pose_3d=seq.observations.pose_3d)
    seq = seq.model_copy(update={"observations": o})

    def everywhere(s):
        return RootEstimate(np.tile([0.0, 1.0, 30.0], (*s.observations.shape, 1)),
                            np.zeros(s.observations.shape, np.uint8))
    plugin(initializers=_init_returning(everywhere))
    res = Pipeline(initializer="returning", refiner="none", smoother="none").run(seq)
    assert (res.invalid_reason[~o.present] == Invalid.ABSENT).all()
    assert not res.valid[~o.present].any()
    assert res.summary()["player_frames_present"] == int(o.present.sum())


class DropFirstFrames(Refiner):
    """Rejects player 0 in the first frames (REFINER)."""

    name = "drop-first"

    def refine(self, sequence, init):
        root, code = init.root_cam.copy(), init.code.copy()
        root[:4, 0] = np.nan
        code[:4, 0] = np.where(code[:4, 0] == 0, Invalid.REFINER, code[:4, 0])
        return RootEstimate(root, code, init.extras)


class FillGaps(Smoother):
    """Fills every gap along a track and calls everything valid (a careless plugin)."""

    name = "fill-gaps"

    def smooth(self, sequence, estimate):
        root = estimate.root_cam.copy()
        for p in range(root.shape[1]):
            ok = np.isfinite(root[:, p, 0])
            if ok.any():
                root[~ok, p] = root[ok, p].mean(0)
        return RootEstimate(root, np.zeros(root.shape[:2], np.uint8), estimate.extras)


def test_a_smoother_cannot_revive_what_the_refiner_rejected(plugin, seq):
    plugin(refiners=DropFirstFrames, smoothers=FillGaps)
    plain = Pipeline(refiner="drop-first", smoother="none").run(seq)
    filled = Pipeline(refiner="drop-first", smoother="fill-gaps").run(seq)
    np.testing.assert_array_equal(filled.invalid_reason, plain.invalid_reason)
    assert (filled.invalid_reason[:4, 0] != 0).all()


class Shifted(CalibrationSource):
    """The clip's own cameras moved 5 m along the pitch's x."""

    name = "shifted"

    def read(self, path, sequence):
        c = sequence.cameras
        centres = c.centers + np.array([5.0, 0.0, 0.0])
        t = -np.einsum("tij,tj->ti", c.R, centres)
        return Cameras(K=c.K, R=c.R, t=t, dist=c.dist, image_size=c.image_size)


class Short(CalibrationSource):
    """Cameras for half the frames."""

    name = "short"

    def read(self, path, sequence):
        return sequence.cameras.slice(slice(0, sequence.num_frames // 2))


class Below(CalibrationSource):
    """Cameras under the pitch: the Cameras checks refuse them inside read(), with no file named."""

    name = "below"

    def read(self, path, sequence):
        c = sequence.cameras
        return Cameras(K=c.K, R=c.R, t=c.t + c.R @ np.array([0.0, 0.0, 500.0]), dist=c.dist,
                       image_size=c.image_size)


@pytest.fixture()
def cal(tmp_path):
    """A calibration file for the test sources above (they read none of it)."""
    path = tmp_path / "cal"
    path.write_text("x")
    return path


def test_a_calibration_sources_error_names_the_calibration_path(plugin, seq, cal):
    plugin(calibration_sources=Below)
    with pytest.raises(InputError, match=rf"^{cal}, field 'cameras.t', frame 0: the camera centre is at z"):
        Pipeline(calibration_source="below", calibration_path=cal).run(seq)


def test_a_loaded_sequence_is_calibrated_like_a_file(plugin, seq, cal):
    plugin(calibration_sources=Shifted)
    plain = Pipeline(refiner="none", smoother="none").run(seq)
    moved = Pipeline(calibration_source="shifted", calibration_path=cal, refiner="none", smoother="none").run(seq)
    both = plain.valid & moved.valid
    assert both.any()
    d = moved.joints_world[both] - plain.joints_world[both]
    assert np.allclose(np.nanmean(d[..., 0]), 5.0, atol=1e-3)


def test_calibrated_cameras_are_checked_and_name_the_calibration_file(plugin, seq, cal):
    plugin(calibration_sources=Short)
    with pytest.raises(InputError, match=rf"{cal}.*field 'cameras'.*cameras have {T // 2} frames, observations {T}"):
        Pipeline(calibration_source="short", calibration_path=cal).run(seq)


def test_calibration_path_without_a_source_is_refused(tmp_path):
    with pytest.raises(PluginError, match="calibration_path needs calibration_source=NAME.*installed: .*fifa-npz"):
        Pipeline(calibration_path=tmp_path)


def test_a_loaded_sequence_asked_by_another_name_is_refused(seq):
    with pytest.raises(InputError, match="sequence 'other' asked of a loaded sequence named 'toy'"):
        Pipeline().run(seq, sequence="other")
    assert Pipeline().run(seq, sequence="toy").sequence == "toy"


@pytest.mark.parametrize("kw,expected", [
    (dict(refiners="tcn"), "unknown Pipeline field 'refiners' (did you mean 'refiner'?); its fields are: "),
    (dict(refiner=None), "Pipeline field 'refiner': expected a refiner name (str); 'none' is the one"),
    (dict(initializer=None), "Pipeline field 'initializer': expected an initializer name (str), got None"),
    (dict(refiner=123), "Pipeline field 'refiner': Input should be a valid string, got 123"),
    (dict(refiner_config="weights=x"), "Pipeline field 'refiner_config': Input should be a valid dictionary"),
])
def test_pipeline_fields_are_one_line_errors(kw, expected):
    with pytest.raises(PluginError) as e:
        Pipeline(**kw)
    assert expected in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("value,shown", [({}, "a dict"), (None, "None"), (123, "an int"), (b"/x", "a bytes"),
                                         (np.zeros(3), "a ndarray")])
def test_run_with_something_that_is_no_input_says_what_it_takes(value, shown):
    with pytest.raises(InputError, match=f"expected a path .* or a loaded Sequence, got {shown}"):
        Pipeline().run(value)
    with pytest.raises(InputError, match="expected a path"):
        next(Pipeline().run_all(value))


def test_run_all_takes_a_loaded_sequence_and_checks_its_arguments(seq):
    (res,) = list(Pipeline().run_all(seq))
    assert res.sequence == "toy"
    with pytest.raises(InputError, match="sequences: expected names"):
        next(Pipeline().run_all(seq, 5))
    with pytest.raises(InputError, match="progress: expected a callable"):
        Pipeline().run(seq, progress=5)


def test_pose_source_config_goes_to_the_source_auto_finds(tmp_path, seq):
    from fieldsdk.io.fifa import write_fifa_dir

    write_fifa_dir(tmp_path / "fifa", [seq])
    assert Pipeline().run(tmp_path / "fifa", "toy").fps == 50.0
    assert Pipeline(pose_source_config={"fps": 25}).run(tmp_path / "fifa", "toy").fps == 25.0
    with pytest.raises(PluginError, match="pose-source 'fifa' config field 'bogus'"):
        Pipeline(pose_source_config={"bogus": 1}).run(tmp_path / "fifa", "toy")


class Greedy(__import__("fieldsdk").stages.PoseSource):
    """Claims every path."""

    name = "greedy"

    def can_read(self, path):
        return True


class Raising(__import__("fieldsdk").stages.PoseSource):
    """Its can_read raises."""

    name = "raising"

    def can_read(self, path):
        raise OSError("disk on fire")


def test_two_pose_sources_claiming_a_path_is_an_error_naming_both(plugin, tmp_path, seq):
    from fieldsdk.io.videojson import write_video_json

    clip = write_video_json(seq, tmp_path / "c.video.json")
    plugin(pose_sources=Greedy)
    with pytest.raises(PluginError, match=r"2 pose sources recognise .*c\.video\.json: greedy, video-json; pick one"):
        Pipeline().run(clip)
    assert Pipeline(pose_source="video-json").run(clip).sequence == "toy"


def test_a_pose_source_whose_can_read_raises_is_named(plugin, tmp_path, seq):
    from fieldsdk.io.videojson import write_video_json

    clip = write_video_json(seq, tmp_path / "c.video.json")
    plugin(pose_sources=Raising)
    with pytest.raises(PluginError, match=r"pose-source 'raising' \(package tests-plugin\) failed deciding whether "
                                          r"it reads .*: OSError: disk on fire"):
        Pipeline().run(clip)


def test_threads_sharing_a_pipeline_each_get_their_own_progress(seq):
    import threading

    pipe = Pipeline(refiner="tcn")
    seen: dict[str, list] = {"a": [], "b": []}
    longer = toy_sequence(frames=3 * T, players=N, seed=2)
    errors = []

    def work(key, s):
        try:
            for _ in range(3):
                pipe.run(s, progress=lambda d, t, k=key: seen[k].append(t))
        except Exception as exc:                      # pragma: no cover - shown by the assert below
            errors.append(exc)
    threads = [threading.Thread(target=work, args=("a", seq)), threading.Thread(target=work, args=("b", longer))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert seen["a"] and seen["b"]
    assert set(seen["a"]) == {T} and set(seen["b"]) == {3 * T}


def test_a_pipeline_is_not_changed_after_it_is_built_and_a_copy_runs_what_it_says(seq):
    p = Pipeline()
    with pytest.raises(PluginError, match="a Pipeline is not changed after it is built"):
        p.refiner = "tcn"
    assert p.refiner == "none"
    p.strict = True                                   # read at run time: it may change
    assert p.strict is True
    with pytest.raises(PluginError, match="'strict': expected True or False"):
        p.strict = "maybe"
    q = Pipeline(refiner="none").model_copy(update={"refiner": "tcn", "smoother": "none"})
    r = q.run(seq)
    assert (q.refiner, q.smoother) == ("tcn", "none")
    assert r.metadata["refiner"]["name"] == "tcn" and r.metadata["smoother"]["name"] == "none"
    with pytest.raises(PluginError, match="unknown refiner 'tcm'"):
        Pipeline().model_copy(update={"refiner": "tcm"})
    same = Pipeline(refiner="tcn").model_copy()
    assert same.refiner == "tcn" and same.run(seq).metadata["refiner"]["name"] == "tcn"


def test_pipelines_are_equal_when_their_fields_are():
    assert Pipeline() == Pipeline()
    assert Pipeline(refiner="tcn") == Pipeline(refiner="tcn")
    assert Pipeline(refiner="tcn") != Pipeline(refiner="none")
    assert Pipeline(smoother_config={"passes": 1}) != Pipeline()


def test_a_sequence_built_in_memory_is_warned_about_once_when_run(seq):
    from fieldsdk.core.data import Observations
    from fieldsdk.core.errors import BadValueWarning, ZeroKeypointsWarning

    o = seq.observations
    kp, boxes = o.keypoints_2d.copy(), o.boxes.copy()
    kp[2, 0, 19] = 0.0
    boxes[3, 1] = [900.0, 400.0, 880.0, 470.0]              # negative size
    s = seq.model_copy(update={"observations": Observations(boxes=boxes, keypoints_2d=kp, pose_3d=o.pose_3d)})
    with pytest.warns(ZeroKeypointsWarning), pytest.warns(BadValueWarning, match="negative size"):
        Pipeline(refiner="none").run(s)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")                       # told once: a second run is quiet
        Pipeline(refiner="none").run(s)
