"""SoccerNet camera JSON -> fieldsdk cameras: projection equality with an independent
implementation of sn-calibration's projection, round trips, the plugin, and errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from fieldsdk import InputError, Pipeline
from fieldsdk.core import geometry as geo
from fieldsdk.calibration import (
    camera_from_soccernet, camera_to_soccernet, cameras_from_soccernet, pan_tilt_roll_to_rotation,
    points_from_soccernet, points_to_soccernet, rotation_to_pan_tilt_roll,
)
from fieldsdk.synth.toy import toy_sequence


def sn_project(cam: dict, X_sn: np.ndarray) -> np.ndarray:
    """sn-calibration's Camera.project_point, written independently (scipy's intrinsic ZXZ Euler).

    rotation = (Rz(pan) Rx(tilt) Rz(roll))^T; x = rotation (X - position); x /= x_z;
    radial (k1, k2) distortion; u = fx x + cx, v = fy y + cy. SoccerNet pitch frame, z down.
    """
    orient = Rotation.from_euler("ZXZ", [cam["pan_degrees"], cam["tilt_degrees"], cam["roll_degrees"]],
                                 degrees=True).as_matrix()
    Xc = (X_sn - np.asarray(cam["position_meters"])) @ orient     # == (orient^T (X - C)^T)^T
    assert (Xc[:, 2] > 1e-3).all()
    xy = Xc[:, :2] / Xc[:, 2:]
    k1, k2 = cam["radial_distortion"][:2]
    r2 = (xy ** 2).sum(-1, keepdims=True)
    xy = xy * (1 + k1 * r2 + k2 * r2 ** 2)
    return np.stack((xy[:, 0] * cam["x_focal_length"] + cam["principal_point"][0],
                     xy[:, 1] * cam["y_focal_length"] + cam["principal_point"][1]), -1)


def sn_camera(pan=-8.0, tilt=78.0, roll=0.7, position=(3.0, 62.0, -14.0), f=2900.0, k=(0.08, -0.02)):
    return {"pan_degrees": pan, "tilt_degrees": tilt, "roll_degrees": roll,
            "position_meters": list(position), "x_focal_length": f, "y_focal_length": f,
            "principal_point": [960.0, 540.0], "radial_distortion": [k[0], k[1], 0, 0, 0, 0],
            "tangential_distortion": [0.0, 0.0], "thin_prism_distortion": [0.0, 0.0, 0.0, 0.0]}


def scene_points_sn() -> np.ndarray:
    """Pitch points and points above it (goal frames, heads) in SoccerNet's frame (z down)."""
    rng = np.random.default_rng(1)
    ground = np.stack((rng.uniform(-30, 30, 200), rng.uniform(-30, 30, 200), np.zeros(200)), -1)
    high = np.stack((rng.uniform(-30, 30, 100), rng.uniform(-30, 30, 100), -rng.uniform(0, 2.5, 100)), -1)
    return np.concatenate((ground, high))


@pytest.mark.parametrize("cam", [sn_camera(), sn_camera(pan=25.0, tilt=72.0, roll=-1.5, position=(-20, 55, -18),
                                                        f=1700.0, k=(-0.2, 0.05))])
def test_projection_matches_soccernet_convention(cam):
    X_sn = scene_points_sn()
    expected = sn_project(cam, X_sn)
    c = camera_from_soccernet(cam)
    X_field = X_sn * np.array([1.0, -1.0, -1.0])      # x kept, y and z flipped
    np.testing.assert_array_equal(points_from_soccernet(X_sn), X_field)
    np.testing.assert_array_equal(points_to_soccernet(X_field), X_sn)
    got = geo.project_world(*(torch.from_numpy(a) for a in (X_field, c["K"], c["R"], c["t"], c["dist"]))).numpy()
    assert np.abs(got - expected).max() < 1e-6
    # fieldsdk's frame: main camera on the -y side, above the pitch (z up)
    C = -c["R"].T @ c["t"]
    assert C[1] < 0 and C[2] > 0
    np.testing.assert_allclose(C, np.asarray(cam["position_meters"]) * [1, -1, -1], atol=1e-12)
    assert c["image_size"] == (1920, 1080)
    assert abs(np.linalg.det(c["R"]) - 1) < 1e-12


def test_rotation_matches_their_closed_form():
    """sn-calibration's expanded rotation matrix (from_json_parameters) equals ours."""
    rng = np.random.default_rng(0)
    for pan, tilt, roll in rng.uniform([-60, 50, -5], [60, 100, 5], (20, 3)):
        p, t, r = np.deg2rad([pan, tilt, roll])
        s, c = np.sin, np.cos
        theirs = np.array([
            [-s(p) * s(r) * c(t) + c(p) * c(r), s(p) * c(r) + s(r) * c(p) * c(t), s(r) * s(t)],
            [-s(p) * c(r) * c(t) - s(r) * c(p), -s(p) * s(r) + c(p) * c(r) * c(t), s(t) * c(r)],
            [s(p) * s(t), -s(t) * c(p), c(t)]])
        np.testing.assert_allclose(pan_tilt_roll_to_rotation(pan, tilt, roll), theirs, atol=1e-14)


def test_round_trip_angles_and_camera():
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(50):
        cam = sn_camera(*rng.uniform([-80, 45, -10], [80, 120, 10]), position=rng.uniform([-40, 40, -25], [40, 90, -5]),
                        f=float(rng.uniform(800, 6000)), k=rng.uniform(-0.3, 0.3, 2))
        back = camera_to_soccernet(**{k: v for k, v in camera_from_soccernet(cam).items() if k != "image_size"})
        for key in ("pan_degrees", "tilt_degrees", "roll_degrees", "x_focal_length", "y_focal_length"):
            worst = max(worst, abs(back[key] - cam[key]))
        for key in ("position_meters", "principal_point", "radial_distortion"):
            worst = max(worst, np.abs(np.subtract(back[key], cam[key])).max())
    assert worst < 1e-9
    R = pan_tilt_roll_to_rotation([10.0, -20.0], [80.0, 95.0], [1.0, -2.0])
    np.testing.assert_allclose(rotation_to_pan_tilt_roll(R), [[10, 80, 1], [-20, 95, -2]], atol=1e-10)


def test_unsupported_distortion_is_an_error_or_dropped():
    cam = sn_camera()
    cam["tangential_distortion"] = [1e-3, 0.0]
    with pytest.raises(InputError, match="tangential_distortion.*p1, p2|field 'tangential_distortion'"):
        camera_from_soccernet(cam, frame=4, file="cams.json")
    with pytest.raises(InputError, match="frame 4"):
        camera_from_soccernet(cam, frame=4)
    dropped = camera_from_soccernet(cam, unsupported_distortion="drop")
    np.testing.assert_allclose(dropped["dist"], cam["radial_distortion"][:2])
    cam = sn_camera()
    cam["radial_distortion"][2] = 0.01
    with pytest.raises(InputError, match="k3..k6"):
        camera_from_soccernet(cam)
    bad = sn_camera()
    del bad["tilt_degrees"]
    with pytest.raises(InputError, match="missing key 'tilt_degrees'"):
        camera_from_soccernet(bad)
    bad = sn_camera()
    bad["position_meters"] = [1, 2]
    with pytest.raises(InputError, match="position_meters.*3 numbers"):
        camera_from_soccernet(bad)


def test_resolution_scaling():
    cam = sn_camera()
    cam["principal_point"] = [480.0, 270.0]
    cam["x_focal_length"] = cam["y_focal_length"] = 1450.0
    cams = cameras_from_soccernet([cam], (1920, 1080))
    np.testing.assert_allclose(cams.K[0], [[2900, 0, 960], [0, 2900, 540], [0, 0, 1]])
    with pytest.raises(InputError, match="aspect ratio"):
        cameras_from_soccernet([cam], (1920, 1200))


def _toy_as_soccernet(seq):
    c = seq.cameras
    return [camera_to_soccernet(c.K[f], c.R[f], c.t[f], c.dist[f]) for f in range(seq.num_frames)]


@pytest.mark.parametrize("layout", ["list", "keyed", "per-frame-dir", "sequence-file"])
def test_plugin_reads_layouts_and_reproduces_cameras(tmp_path, layout):
    seq = toy_sequence(frames=6, players=3)
    docs = _toy_as_soccernet(seq)
    if layout == "list":
        path = tmp_path / "cams.json"
        path.write_text(json.dumps(docs))
    elif layout == "keyed":
        path = tmp_path / "cams.json"
        path.write_text(json.dumps({"cameras": {str(i): d for i, d in enumerate(docs)}}))
    elif layout == "per-frame-dir":
        path = tmp_path / "frames"
        path.mkdir()
        for i, d in enumerate(docs):
            (path / f"camera_{i:06d}.json").write_text(json.dumps(d))
    else:
        path = tmp_path
        (tmp_path / f"{seq.name}.json").write_text(json.dumps(docs))
    pipe = Pipeline(calibration_source="soccernet-json", calibration_path=path)
    got = pipe.load(seq).cameras
    for name in ("K", "R", "t", "dist"):
        np.testing.assert_allclose(getattr(got, name), getattr(seq.cameras, name), atol=1e-9)
    # the whole pipeline gives the same answer on the converted cameras
    a, b = Pipeline().run(seq), pipe.run(seq)
    np.testing.assert_allclose(a.joints_world, b.joints_world, atol=1e-4, equal_nan=True)


def test_plugin_static_camera_and_errors(tmp_path):
    seq = toy_sequence(frames=4, players=2)
    one = _toy_as_soccernet(seq)[0]
    (tmp_path / "static.json").write_text(json.dumps(one))
    cams = Pipeline(calibration_source="soccernet-json", calibration_path=tmp_path / "static.json").load(seq).cameras
    assert cams.num_frames == 4 and np.allclose(cams.R[3], seq.cameras.R[0])
    (tmp_path / "short.json").write_text(json.dumps([one, one]))
    with pytest.raises(InputError, match="short.json.*2 cameras.*4 frames"):
        Pipeline(calibration_source="soccernet-json", calibration_path=tmp_path / "short.json").load(seq)
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(InputError, match="broken.json.*invalid JSON"):
        Pipeline(calibration_source="soccernet-json", calibration_path=tmp_path / "broken.json").load(seq)
    bad = dict(one, x_focal_length="wide")
    (tmp_path / "bad.json").write_text(json.dumps([one, bad, one, one]))
    with pytest.raises(InputError, match="bad.json, field 'x_focal_length', frame 1"):
        Pipeline(calibration_source="soccernet-json", calibration_path=tmp_path / "bad.json").load(seq)
    # a camera the checks refuse: the file and its own field named, the frame's z-up reading explained
    below = dict(one, position_meters=[one["position_meters"][0], one["position_meters"][1],
                                       -one["position_meters"][2]])          # SoccerNet z down: under the pitch
    (tmp_path / "below.json").write_text(json.dumps([one, below, one, one]))
    with pytest.raises(InputError, match=r"below.json, field 'position_meters', frame 1: the camera centre is at "
                                         r"z = .* SoccerNet's position_meters has z down"):
        Pipeline(calibration_source="soccernet-json", calibration_path=tmp_path / "below.json").load(seq)


def test_the_derived_image_size_is_explained():
    cam = sn_camera()
    cam["principal_point"] = [501.0, 246.0]                        # off centre, as broadcast ones are
    with pytest.raises(InputError, match=r"1002x492 images \(twice the first frame's principal point.*"
                                         r"source_image_size=\[W, H\]"):
        cameras_from_soccernet([cam], (1920, 1080))
