"""`fieldsdk run --initializer ray-ground --refiner none` against an independent implementation.

The independent side reads the FIFA-layout directory with plain numpy, undistorts with
``cv2.undistortPoints`` and does the ray/plane maths by hand: no fieldsdk.core.geometry, no
fieldsdk reader. Scenes (ours, noise-free, with ground truth) are written with
``fieldsdk.io.fifa.write_fifa_dir``: the toy scene, and toy players placed on the pitch in
front of every real camera of ../shared/data (its K, k per frame and its R, t), frames of
largest k1 (up to 0.99) included. Roots must agree to < 1 mm.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
from click.testing import CliRunner

from fieldsdk.cli import cli
from fieldsdk.core.data import Cameras, Observations, Sequence
from fieldsdk.io.fifa import write_fifa_dir
from fieldsdk.synth.toy import template_skeleton, toy_sequence

FEET = (11, 14, 19, 20, 21, 22, 23, 24)    # BODY_25 ankles, big/small toes, heels
HIPS = (9, 12)
CV_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


# --- the independent implementation -----------------------------------------------------
def independent_ray_ground(root: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The paper's equation on one sequence of a FIFA directory: ``root_cam (T, N, 3)``, ``valid (T, N)``."""
    with np.load(root / "cameras" / f"{name}.npz", allow_pickle=False) as z:
        K, k, R, t = z["K"], z["k"], z["R"], z["t"]
    boxes = np.load(root / "boxes" / f"{name}.npy", allow_pickle=False)
    kp = np.load(root / "skel_2d" / f"{name}.npy", allow_pickle=False)
    s3 = np.load(root / "skel_3d" / f"{name}.npy", allow_pickle=False)
    T, N = boxes.shape[:2]
    if R.shape[0] == 1:
        R, t = np.repeat(R, T, 0), np.repeat(t.reshape(1, 3), T, 0)
    rel = s3 - 0.5 * (s3[:, :, HIPS[0]] + s3[:, :, HIPS[1]])[:, :, None]      # re-centred on the hips
    out = np.full((T, N, 3), np.nan)
    for f in range(T):
        C = -R[f].T @ t[f]
        picks = []
        for n in range(N):
            if not np.isfinite(boxes[f, n]).all():
                continue
            ok = [j for j in FEET if np.isfinite(kp[f, n, j]).all() and np.isfinite(rel[f, n, j]).all()]
            if ok:
                picks.append((n, max(ok, key=lambda j: kp[f, n, j, 1])))
        if not picks:
            continue
        uv = np.array([kp[f, n, j] for n, j in picks], dtype=np.float64)[:, None, :]
        xy = cv2.undistortPoints(uv, K[f], k[f], criteria=CV_CRITERIA)[:, 0]
        for (n, j), (x, y) in zip(picks, xy):
            ray = np.array([x, y, 1.0])
            d = R[f].T @ ray
            if abs(d[2]) < 1e-12:
                continue
            lam = -C[2] / d[2]
            if lam > 0:
                out[f, n] = lam * ray - rel[f, n, j]
    return out, np.isfinite(out).all(-1)


# --- scenes ------------------------------------------------------------------------------
def _knock_out(seq: Sequence, rng: np.random.Generator) -> Sequence:
    """A few absent player-frames and invalid foot keypoints, so the masks are compared too."""
    o = seq.observations
    boxes, kp, jv = o.boxes.copy(), o.keypoints_2d.copy(), o.joint_valid.copy()
    T, N = boxes.shape[:2]
    for _ in range(max(1, T * N // 12)):
        f, n = rng.integers(T), rng.integers(N)
        boxes[f, n], kp[f, n] = np.nan, np.nan
    for _ in range(max(1, T * N // 6)):
        f, n = rng.integers(T), rng.integers(N)
        jv[f, n, rng.choice(FEET, size=rng.integers(1, 9), replace=False)] = False
    obs = Observations(boxes=boxes, keypoints_2d=kp, pose_3d=o.pose_3d, joint_valid=jv)
    return seq.model_copy(update={"observations": obs})


def _players_in_front_of(K, k, R, t, n_players, rng):
    """World skeletons ``(T, n, 25, 3)`` standing where rays through random pixels meet the pitch."""
    T = len(K)
    C = -R.T @ t
    gt = np.zeros((T, n_players, 25, 3))
    for f in range(T):
        uv = np.stack((rng.uniform(150, 1770, n_players), rng.uniform(380, 1000, n_players)), -1)
        xy = cv2.undistortPoints(uv[:, None, :], K[f], k[f], criteria=CV_CRITERIA)[:, 0]
        d = np.concatenate((xy, np.ones((n_players, 1))), 1) @ R        # R^T ray, per row
        lam = -C[2] / d[:, 2]
        assert (lam > 0).all()
        ground = C + lam[:, None] * d
        for p in range(n_players):
            gt[f, p] = template_skeleton(ground[p, :2], rng.uniform(-np.pi, np.pi), rng.uniform(1.65, 1.95))
    return gt


def _real_camera_sequence(path: Path, rng: np.random.Generator, frames: int = 5, players: int = 8) -> Sequence:
    with np.load(path, allow_pickle=False) as z:
        K_all, k_all, R0, t0 = z["K"], z["k"], z["R"][0], z["t"][0]
    sel = [int(np.argmax(k_all[:, 0])), int(np.argmin(K_all[:, 0, 0]))]
    sel += rng.choice(len(K_all), frames - len(sel), replace=False).tolist()
    K, k = K_all[sel], k_all[sel]
    gt = _players_in_front_of(K, k, R0, t0, players, rng)
    X_cam = np.einsum("ij,tnkj->tnki", R0, gt) + t0
    kp = np.stack([cv2.projectPoints(X_cam[f].reshape(-1, 3), np.zeros(3), np.zeros(3), K[f], k[f])[0]
                   .reshape(players, 25, 2) for f in range(frames)])
    boxes = np.concatenate((kp.min(2), kp.max(2)), -1)
    cams = Cameras(K=K, R=np.repeat(R0[None], frames, 0), t=np.repeat(t0[None], frames, 0), dist=k[:, :2])
    return Sequence(name=path.stem, cameras=cams,
                    observations=Observations(boxes=boxes, keypoints_2d=kp, pose_3d=X_cam),
                    joints_world_gt=gt, source="toy players, real camera")


def _run_cli(data: Path, out: Path) -> str:
    res = CliRunner().invoke(cli, ["run", "--initializer", "ray-ground", "--refiner", "none", "--smoother", "none", str(data),
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return res.output


def _compare(data: Path, out: Path, output: str, names: list[str]) -> float:
    """Check every sequence; return the worst root difference (m)."""
    worst = 0.0
    for name in names:
        with np.load(out / f"{name}.npz", allow_pickle=False) as z:
            root_cam, valid, jw = z["root_cam"].astype(np.float64), z["valid"], z["joints_world"]
        ref, ref_valid = independent_ray_ground(data, name)
        np.testing.assert_array_equal(valid, ref_valid, err_msg=name)
        assert valid.sum() > 0.5 * valid.size
        worst = max(worst, float(np.abs(root_cam[valid] - ref[valid]).max()))
        # both are the ground truth where the lowest foot keypoint is one on the pitch: the
        # scenes are noise-free, and a knocked-out toe may leave an ankle (8 cm up) lowest
        gt = np.load(data / "joints_3d_gt" / f"{name}.npy", allow_pickle=False)
        kp = np.load(data / "skel_2d" / f"{name}.npy", allow_pickle=False)
        all_feet = valid & np.isfinite(kp[:, :, list(FEET)]).all((-1, -2))
        assert all_feet.sum() > 0.3 * valid.size
        assert np.abs(jw[all_feet] - gt[all_feet]).max() < 1e-3, name
        # the summary line reports root error and World MPJPE, as measured here from the file
        line = next(ln.strip() for ln in re.split(r"[\r\n]", output) if ln.strip().startswith(f"{name}:"))
        m = re.search(r"([\d,]+) evaluated against ground truth.*: root error ([\d.]+) cm, World MPJPE ([\d.]+) cm",
                      line)
        assert m, line
        root_err = np.linalg.norm(0.5 * (jw[:, :, 9] + jw[:, :, 12]) - 0.5 * (gt[:, :, 9] + gt[:, :, 12]), axis=-1)
        mpjpe = np.nanmean(np.linalg.norm(jw - gt, axis=-1)[valid])
        assert int(m.group(1).replace(",", "")) == valid.sum()
        assert abs(float(m.group(2)) - 100 * root_err[valid].mean()) <= 0.006, line
        assert abs(float(m.group(3)) - 100 * mpjpe) <= 0.006, line
    print(f"{len(names)} sequences: worst |root_cam - independent| = {worst * 1e3:.2e} mm")
    assert worst < 1e-3, worst
    return worst


def test_toy_scene_matches_independent_implementation(tmp_path):
    rng = np.random.default_rng(0)
    seqs = [_knock_out(toy_sequence(frames=8, players=6, seed=s, k1=k1, k2=k2, name=f"toy_{i}"), rng)
            for i, (s, k1, k2) in enumerate([(0, 0.3, 0.6), (1, 0.99, 2.0), (2, 0.99, -1.06), (3, 0.0, 0.0)])]
    data = write_fifa_dir(tmp_path / "fifa", seqs)
    output = _run_cli(data, tmp_path / "out")
    _compare(data, tmp_path / "out", output, [s.name for s in seqs])


def test_real_cameras_match_independent_implementation(tmp_path, fifa_camera_files):
    rng = np.random.default_rng(1)
    seqs = [_knock_out(_real_camera_sequence(p, rng), rng) for p in fifa_camera_files]
    assert max(float(s.cameras.dist[:, 0].max()) for s in seqs) > 0.98      # strongly distorted included
    # as the real files: R, t of the first frame only (read as a static camera)
    data = write_fifa_dir(tmp_path / "fifa", seqs, static_camera=True)
    with np.load(data / "cameras" / f"{seqs[0].name}.npz") as z:
        assert z["R"].shape == (1, 3, 3)
    output = _run_cli(data, tmp_path / "out")
    _compare(data, tmp_path / "out", output, [s.name for s in seqs])


def test_independent_implementation_is_not_trivially_equal(tmp_path):
    """Guard for the comparison itself: a wrong foot choice or a skipped undistortion shows up."""
    seq = toy_sequence(frames=4, players=4, k1=0.99, k2=2.0, name="toy")
    data = write_fifa_dir(tmp_path / "fifa", [seq])
    ref, valid = independent_ray_ground(data, "toy")
    with np.load(data / "cameras" / "toy.npz") as z:
        z_k = dict(z)
    z_k["k"] = np.zeros_like(z_k["k"])                                   # drop the distortion
    np.savez(data / "cameras" / "toy.npz", **z_k)
    wrong, _ = independent_ray_ground(data, "toy")
    assert valid.all() and np.abs(wrong - ref).max() > 0.1
