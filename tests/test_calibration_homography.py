"""Pitch homography -> K, R, t: exact recovery on synthetic cameras for every template
convention, OpenCV cross-check, errors, the ``homography`` plugin, and the real WC14 data."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from fieldsdk import InputError, Pipeline
from fieldsdk.core import geometry as geo
from fieldsdk.calibration import (
    PitchTemplate, camera_homography, decompose_homography, focal_estimates, template_to_world,
)
from fieldsdk.synth.toy import level_camera, toy_sequence

SHARED = Path(os.environ.get("FIELDSDK_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
WC14 = SHARED / "wc14"


def broadcast_camera(f=2500.0, center=(8.0, -70.0, 14.0), target=(15.0, 5.0, 0.0), roll=0.01, pp=(640.0, 360.0)):
    R, t = level_camera(np.asarray(center, float), np.asarray(target, float))
    c, s = np.cos(roll), np.sin(roll)
    Rr = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    R = Rr @ R
    t = -R @ np.asarray(center, float)
    K = np.array([[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1.0]])
    return K, R, t


TEMPLATES = [PitchTemplate(units=u, origin=o, y_axis=y) for u in ("metres", "yards")
             for o in ("centre", "corner") for y in ("away", "toward")]


@pytest.mark.parametrize("template", TEMPLATES, ids=lambda t: f"{t.units}-{t.origin}-{t.y_axis}")
@pytest.mark.parametrize("auto", [False, True])
def test_exact_recovery_for_every_template_convention(template, auto):
    K, R, t = broadcast_camera()
    H = camera_homography(K, R, t) @ template_to_world(template)      # template -> image
    H = -3.7 * H                                                     # any scale and sign
    tpl = template.model_copy(update={"y_axis": "auto"}) if auto else template
    cam = decompose_homography(H, (1280, 720), template=tpl, refine=False)
    assert cam.y_axis == template.y_axis
    np.testing.assert_allclose(cam.K, K, rtol=1e-9)
    np.testing.assert_allclose(cam.R, R, atol=1e-9)
    np.testing.assert_allclose(cam.t, t, atol=1e-7)
    assert cam.well_posed and cam.focal_agreement < 1e-9 and cam.max_error_px < 1e-6
    refined = decompose_homography(H, (1280, 720), template=tpl)
    np.testing.assert_allclose(refined.center, -R.T @ t, atol=1e-6)


def test_known_off_centre_principal_point():
    K, R, t = broadcast_camera(f=1800.0, pp=(600.0, 385.0))
    tpl = PitchTemplate(units="yards", origin="corner", y_axis="toward")
    H = camera_homography(K, R, t) @ template_to_world(tpl)
    cam = decompose_homography(H, (1280, 720), principal_point=(600.0, 385.0), template=tpl)
    np.testing.assert_allclose(cam.K, K, rtol=1e-9)
    np.testing.assert_allclose(cam.R, R, atol=1e-9)
    assert cam.well_posed
    centred = decompose_homography(H, (1280, 720), template=tpl)     # wrong assumption: not well posed
    assert not centred.well_posed and centred.max_error_px > 0.1


def test_noisy_homography_is_refined_and_flagged():
    K, R, t = broadcast_camera(f=3200.0, center=(-10, -75, 16))
    tpl = PitchTemplate(units="yards", origin="corner", y_axis="toward")
    H = camera_homography(K, R, t) @ template_to_world(tpl)
    Hn = H @ np.diag([1.0, 1.06, 1.0])       # a template stretched across: no square-pixel camera fits
    closed = decompose_homography(Hn, (1280, 720), template=tpl, refine=False)
    fitted = decompose_homography(Hn, (1280, 720), template=tpl)
    assert fitted.mean_error_px < closed.mean_error_px
    assert not fitted.well_posed and fitted.focal_agreement > 0.02


def test_camera_homography_matches_opencv_projection():
    K, R, t = broadcast_camera()
    X = np.stack(np.meshgrid(np.linspace(-50, 50, 11), np.linspace(-30, 30, 7)), -1).reshape(-1, 2)
    uv_cv, _ = cv2.projectPoints(np.c_[X, np.zeros(len(X))], cv2.Rodrigues(R)[0], t, K, None)
    q = np.c_[X, np.ones(len(X))] @ camera_homography(K, R, t).T
    np.testing.assert_allclose(q[:, :2] / q[:, 2:], uv_cv.reshape(-1, 2), atol=1e-8)
    fe = focal_estimates(camera_homography(K, R, t), (640, 360))
    np.testing.assert_allclose(fe, [2500, 2500], rtol=1e-9)


def test_errors():
    K, R, t = broadcast_camera()
    tpl = PitchTemplate(y_axis="away")
    H = camera_homography(K, R, t)
    with pytest.raises(InputError, match="below the pitch with the template's y axis 'toward' and x axis 'right': "
                                         "one of the two runs the other way; expected y_axis='away' .* or x_axis='left'"):
        decompose_homography(H, (1280, 720), template=PitchTemplate(y_axis="toward"))
    for bad, what in ((np.nan, "NaN"), (np.inf, "inf")):
        Hb = H.copy()
        Hb[1, 2] = bad
        with pytest.raises(InputError, match=f"expected a finite 3x3 homography, got {what} in it"):
            decompose_homography(Hb, (1280, 720), template=tpl)
    with pytest.raises(InputError, match="singular"):
        decompose_homography(np.ones((3, 3)), (1280, 720), template=tpl)
    with pytest.raises(InputError, match="3x3"):
        decompose_homography(np.eye(4), (1280, 720))
    far = np.array([[1, 0, 5000], [0, 1, 5000], [0, 0, 1.0]])
    with pytest.raises(InputError, match="pitch grid points inside"):
        decompose_homography(far, (1280, 720), template=tpl)


def test_a_camera_panned_exactly_to_the_centre_is_well_posed():
    """Pan 0, roll 0: the orthogonality constraint is 0 = 0 (any focal length); the other one decides."""
    R, t = level_camera(np.array([0.0, -70.0, 15.0]), np.zeros(3))
    K = np.array([[3000.0, 0, 960], [0, 3000.0, 540], [0, 0, 1]])
    cam = decompose_homography(camera_homography(K, R, t), (1920, 1080), template=PitchTemplate(y_axis="away"))
    assert np.isnan(cam.focal_estimates[0]) and cam.focal_estimates[1] == pytest.approx(3000)
    assert cam.well_posed and cam.focal_agreement < 1e-9
    np.testing.assert_allclose(cam.center, [0.0, -70.0, 15.0], atol=1e-6)


def test_a_template_from_the_other_goal():
    """x running the other way: with y_axis=auto the pitch comes out turned half round (the camera on the
    far side of the pitch, which a warning says); x_axis=left recovers the camera."""
    from fieldsdk.calibration import cameras_from_homographies
    from fieldsdk.core.errors import FarSideCameraWarning

    K, R, t = broadcast_camera(center=(10.0, -70.0, 15.0))
    left = PitchTemplate(x_axis="left", y_axis="away")
    H = camera_homography(K, R, t) @ template_to_world(left)
    turned = decompose_homography(H, (1280, 720), template=PitchTemplate())
    np.testing.assert_allclose(turned.center, [-10.0, 70.0, 15.0], atol=1e-6)      # half a turn, fits exactly
    with pytest.warns(FarSideCameraWarning, match=r"y = \+70.0 m .*on the far side of the pitch.*x_axis=left"):
        cameras_from_homographies(H[None], 4, (1280, 720), template=PitchTemplate(), file="h.npy")
    cam = decompose_homography(H, (1280, 720), template=PitchTemplate(x_axis="left"))
    np.testing.assert_allclose(cam.center, [10.0, -70.0, 15.0], atol=1e-6)
    jump = np.stack([camera_homography(K, R, t)] * 3 + [H])                        # one frame's template reversed
    with pytest.warns(FarSideCameraWarning, match="in 1 of 4 frames .*frame 3"):
        cameras_from_homographies(jump, 4, (1280, 720), template=PitchTemplate(), file="h.npy")


def test_an_empty_text_file_says_so(tmp_path):
    from fieldsdk.calibration.files import read_homography_file

    (tmp_path / "h.txt").write_text("\n")
    with pytest.raises(InputError, match="holds no numbers"):
        read_homography_file(tmp_path / "h.txt")


def _toy_homographies(seq, template):
    c = seq.cameras
    return np.stack([camera_homography(c.K[f], c.R[f], c.t[f]) @ template_to_world(template)
                     for f in range(seq.num_frames)])


@pytest.mark.parametrize("fmt", ["npy", "txt", "json", "json-keyed"])
def test_plugin_reads_formats(tmp_path, fmt):
    seq = toy_sequence(frames=5, players=2)
    tpl = PitchTemplate(units="yards", origin="corner", y_axis="toward")
    Hs = _toy_homographies(seq, tpl)
    path = tmp_path / f"{seq.name}.{fmt.split('-')[0]}"
    if fmt == "npy":
        np.save(path, Hs)
    elif fmt == "txt":
        np.savetxt(path, Hs.reshape(-1, 9))
    elif fmt == "json":
        path.write_text(json.dumps({"homographies": Hs.tolist()}))
    else:
        path.write_text(json.dumps({str(i): h.tolist() for i, h in enumerate(Hs)}))
    src_dir = tmp_path  # a directory with {sequence}.{ext}
    cams = Pipeline(calibration_source="homography", calibration_path=src_dir,
                    calibration_source_config={"units": "yards", "origin": "corner",
                                               "principal_point": [960.0, 540.0]}).load(seq).cameras
    np.testing.assert_allclose(cams.K, seq.cameras.K, rtol=1e-7)
    np.testing.assert_allclose(cams.R, seq.cameras.R, atol=1e-7)
    np.testing.assert_allclose(cams.t, seq.cameras.t, atol=1e-5)
    assert np.all(cams.dist == 0)


def test_plugin_rescales_single_homography_and_reports(tmp_path):
    seq = toy_sequence(frames=3, players=2)
    K, R, t = broadcast_camera(pp=(640.0, 360.0))
    H = camera_homography(K, R, t)                         # 1280x720 image, metres, centre, y away
    np.savetxt(tmp_path / "h.txt", H)
    from fieldsdk.registry import get_registry
    src = get_registry().create("calibration-source", "homography", {"homography_image_size": [1280, 720]})
    cams = src.read(tmp_path / "h.txt", seq)
    np.testing.assert_allclose(cams.K[2], np.diag([1.5, 1.5, 1.0]) @ K, rtol=1e-8)
    np.testing.assert_allclose(cams.R[0], R, atol=1e-8)
    assert src.report["well_posed"] == 3 and src.report["max_error_px"] < 1e-6
    np.save(tmp_path / "two.npy", np.stack([H, H]))
    with pytest.raises(InputError, match="two.npy.*2 homographies.*3 frames"):
        src.read(tmp_path / "two.npy", seq)
    Hbad = H.copy()
    Hbad[0, 1] += 0.4 * abs(H[0, 0])
    np.save(tmp_path / "bad.npy", np.stack([H, Hbad, H]))
    strict = get_registry().create("calibration-source", "homography",
                                   {"homography_image_size": [1280, 720], "require_well_posed": True})
    with pytest.raises(InputError, match="bad.npy, frame 1: ill-posed"):
        strict.read(tmp_path / "bad.npy", seq)
    with pytest.warns(UserWarning, match="1 of 3 homographies are not well posed"):
        src.read(tmp_path / "bad.npy", seq)


def _wc14_homographies():
    sio = pytest.importorskip("scipy.io")
    Hs, names = [], []
    for split in ("test", "train_val"):
        for e in sio.loadmat(WC14 / f"{split}.mat")["annotation"][0]:
            Hs.append(np.asarray(e["homography"], dtype=np.float64))
            names.append(f"{split}/{e['image_name'][0]}")
    return Hs, names


@pytest.mark.realdata
@pytest.mark.skipif(not (WC14 / "test.mat").is_file(), reason=f"WC14 data not found at {WC14} (set FIELDSDK_SHARED_DATA)")
def test_wc14_real_homographies(capsys):
    """Every well-posed WC14 homography: the recovered camera reprojects the visible pitch to < 1 px.

    The homographies map the template in yards (115 x 74, origin at a corner, y toward the
    main camera) to 1280x720 images; the template points of worldcup2014.mat are in metres.
    """
    sio = pytest.importorskip("scipy.io")
    tpl = PitchTemplate(units="yards", origin="corner")          # y axis found automatically
    lines = sio.loadmat(WC14 / "worldcup2014.mat")["points"] / 0.9144   # marking points, metres -> yards
    Hs, names = _wc14_homographies()
    xs, ys = np.meshgrid(np.linspace(0, 115, 116), np.linspace(0, 74, 75))
    grid = np.concatenate((np.stack((xs.ravel(), ys.ravel()), -1), lines))
    M = template_to_world(tpl, "toward")
    worst, well, all_err = 0.0, 0, []
    for H, name in zip(Hs, names):
        cam = decompose_homography(H, (1280, 720), template=tpl)
        assert cam.y_axis == "toward" and cam.center[2] > 0 and cam.center[1] < 0, name
        # the recovered camera, through fieldsdk's own projection, vs the homography
        q = np.c_[grid, np.ones(len(grid))] @ H.T
        q = q * np.sign(np.median(q[:, 2]))
        uv_h = q[:, :2] / q[:, 2:]
        vis = (q[:, 2] > 0) & (uv_h[:, 0] >= 0) & (uv_h[:, 0] <= 1280) & (uv_h[:, 1] >= 0) & (uv_h[:, 1] <= 720)
        Xw = np.c_[grid[vis], np.ones(vis.sum())] @ M.T
        Xw[:, 2] = 0
        uv = geo.project_world(*(torch.from_numpy(a) for a in (Xw, cam.K, cam.R, cam.t, np.zeros(2)))).numpy()
        err = float(np.abs(np.linalg.norm(uv - uv_h[vis], axis=-1)).max())
        all_err.append(err)
        if cam.well_posed:
            assert 5 < cam.center[2] < 40 and 40 < -cam.center[1] < 120, name   # a broadcast gantry
            well += 1
            worst = max(worst, err)
            assert err < 1.0, f"{name}: {err:.3f} px"
    all_err = np.array(all_err)
    with capsys.disabled():
        print(f"\nWC14: {well} of {len(Hs)} homographies well posed (focal estimates agree within 2 %); "
              f"their max reprojection error {worst:.3f} px; all images: {(all_err < 1).sum()} under 1 px, "
              f"median max error {np.median(all_err):.2f} px")
    assert well >= 10


def test_plugin_json_describes_its_template(tmp_path):
    seq = toy_sequence(frames=3, players=2)
    tpl = PitchTemplate(units="yards", origin="corner", y_axis="toward")
    S = np.diag([1280 / 1920, 720 / 1080, 1.0])            # the homographies map into 1280x720 images
    Hs = S @ _toy_homographies(seq, tpl)
    doc = {"units": "yards", "origin": "corner", "homography_image_size": [1280, 720],
           "principal_point": [640, 360], "homographies": Hs.tolist()}
    (tmp_path / "h.json").write_text(json.dumps(doc))
    pipe = Pipeline(calibration_source="homography", calibration_path=tmp_path / "h.json")
    cams = pipe.load(seq).cameras
    np.testing.assert_allclose(cams.R, seq.cameras.R, atol=1e-7)
    report = pipe.run(seq).metadata["calibration_source"]["report"]      # diagnostics travel with the result
    assert report["well_posed"] == 3 and report["max_error_px"] < 1e-5 and report["ill_posed_frames"] == []
    np.testing.assert_allclose(cams.K, seq.cameras.K, rtol=1e-7)
    # an explicit config value wins over the file's (metres: the pitch no longer fits the image)
    with pytest.raises(InputError, match="h.json, field 'homography', frame 0"):
        Pipeline(calibration_source="homography", calibration_path=tmp_path / "h.json",
                 calibration_source_config={"units": "metres", "origin": "centre", "y_axis": "away"}).load(seq)
    (tmp_path / "bad.json").write_text(json.dumps({**doc, "units": "feet"}))
    with pytest.raises(InputError, match="bad.json, field 'units'"):
        Pipeline(calibration_source="homography", calibration_path=tmp_path / "bad.json").load(seq)
