"""The FIFA Skeletal Tracking Light 2026 directory layout: reader and writer.

::

    DIR/sequences.txt              one sequence name per line
    DIR/pitch_points.txt           optional, rows "x y z" on the pitch markings
    DIR/cameras/{seq}.npz          K (T,3,3), k (T,5) = (k1,k2,p1,p2,k3), R (T|1,3,3), t (T|1,3)
    DIR/boxes/{seq}.npy            (T,N,4) XYXY pixels, NaN absent
    DIR/skel_2d/{seq}.npy          (T,N,25,2) BODY_25 pixels
    DIR/skel_3d/{seq}.npy          (T,N,25,3) metres, camera axes (any origin; re-centred)
    DIR/joints_3d_gt/{seq}.npy     optional (T,N,25,3) world metres, NaN absent

Cameras with first-frame-only ``R``/``t`` are read as a static camera, with a warning.
"""

from __future__ import annotations

import warnings
import zipfile
from pathlib import Path

import numpy as np

from ..data import Cameras, Observations, Sequence
from ..errors import InputError
from .atomic import atomic_path

REQUIRED = ("cameras", "boxes", "skel_2d", "skel_3d")


class StaticCameraWarning(UserWarning):
    """A camera file has R, t for the first frame only."""


def is_fifa_dir(path: Path) -> bool:
    path = Path(path)
    return path.is_dir() and ((path / "sequences.txt").is_file() or (path / "cameras").is_dir())


def sequence_names(root: Path) -> list[str]:
    """Names listed in ``sequences.txt`` (or, without it, the camera files present)."""
    root = Path(root)
    listing = root / "sequences.txt"
    if listing.is_file():
        names = [ln.strip() for ln in listing.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        if not names:
            raise InputError("lists no sequence", file=str(listing))
        return names
    cams = root / "cameras"
    if not cams.is_dir():
        raise InputError("not a FIFA-layout directory: expected sequences.txt or cameras/", file=str(root))
    return sorted(p.stem for p in cams.glob("*.npz"))


def _load_npy(path: Path, field: str) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"missing file (the sequence is listed in sequences.txt); expected {field}",
                         file=str(path))
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"not a readable .npy array ({exc})", file=str(path)) from None


def read_cameras(path: Path, frames: int | None = None, image_size=(1920, 1080)) -> Cameras:
    """Read a FIFA camera ``.npz``; broadcast first-frame-only R, t to ``frames`` frames."""
    path = Path(path)
    if not path.is_file():
        raise InputError("missing camera file", file=str(path))
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"not a readable .npz archive ({exc})", file=str(path)) from None
    for key in ("K", "k", "R", "t"):
        if key not in data:
            raise InputError(f"missing array '{key}'; the file has {sorted(data)}", file=str(path), field=key)
    K, k, R, t = (np.asarray(data[x], dtype=np.float64) for x in ("K", "k", "R", "t"))
    if K.ndim == 2:
        K = K[None]
    T = frames if frames is not None else K.shape[0]
    if K.shape[0] == 1 and T > 1:
        K = np.repeat(K, T, axis=0)
    if k.ndim == 1:
        k = np.repeat(k[None], T, axis=0)
    if k.shape[-1] < 2:
        raise InputError(f"expected distortion (T, 5) = (k1, k2, p1, p2, k3), got {k.shape}",
                         file=str(path), field="k")
    if k.shape[-1] > 2 and np.abs(k[..., 2:]).max(initial=0) > 1e-12:
        warnings.warn(f"{path}: tangential/k3 distortion is not modelled and is ignored", stacklevel=2)
    if R.ndim == 2:
        R, t = R[None], t.reshape(1, 3)
    if R.shape[0] == 1 and T > 1:
        warnings.warn(f"{path}: R and t are given for the first frame only; treating the camera "
                      "as static (rotation fixed over the clip)", StaticCameraWarning, stacklevel=2)
        R, t = np.repeat(R, T, axis=0), np.repeat(t.reshape(1, 3), T, axis=0)
    for name, arr in (("K", K), ("k", k), ("R", R), ("t", t)):
        if arr.shape[0] != T:
            raise InputError(f"has {arr.shape[0]} frames, expected {T}", file=str(path), field=name)
    try:
        return Cameras(K=K, R=R, t=t, dist=k[:, :2], image_size=tuple(image_size))
    except InputError as exc:
        raise exc.at(str(path)) from None


def read_pitch_points(path: Path) -> np.ndarray | None:
    path = Path(path)
    if not path.is_file():
        return None
    try:
        pts = np.loadtxt(path, ndmin=2)
    except ValueError as exc:
        raise InputError(f"expected rows of 'x y z' numbers ({exc})", file=str(path)) from None
    if pts.shape[1] != 3:
        raise InputError(f"expected 3 columns (x y z), got {pts.shape[1]}", file=str(path))
    return pts


def read_sequence(root: Path, name: str, fps: float = 50.0) -> Sequence:
    """Load sequence ``name`` from a FIFA-layout directory ``root``."""
    root = Path(root)
    if name not in sequence_names(root):
        raise InputError(f"sequence '{name}' is not listed; available: {', '.join(sequence_names(root))}",
                         file=str(root / "sequences.txt"))
    files = {d: root / d / f"{name}.npy" for d in ("boxes", "skel_2d", "skel_3d")}
    arrays = {d: _load_npy(p, d) for d, p in files.items()}
    T = arrays["boxes"].shape[0] if arrays["boxes"].ndim >= 1 else 0
    cameras = read_cameras(root / "cameras" / f"{name}.npz", frames=T)
    try:
        obs = Observations(boxes=arrays["boxes"], keypoints_2d=arrays["skel_2d"], pose_3d=arrays["skel_3d"])
    except InputError as exc:
        field = (exc.field or "").split(".")[-1]
        mapping = {"boxes": "boxes", "keypoints_2d": "skel_2d", "pose_3d": "skel_3d"}
        raise exc.at(str(files.get(mapping.get(field, "boxes")))) from None
    gt_path = root / "joints_3d_gt" / f"{name}.npy"
    gt = _load_npy(gt_path, "joints_3d_gt") if gt_path.is_file() else None
    try:
        return Sequence(name=name, fps=fps, cameras=cameras, observations=obs, joints_world_gt=gt,
                        pitch_points=read_pitch_points(root / "pitch_points.txt"), source=str(root))
    except InputError as exc:
        raise exc.at(str(gt_path) if exc.field == "joints_3d_gt" else str(root)) from None


def write_fifa_dir(root: Path, sequences: list[Sequence], *, pitch_points: np.ndarray | None = None,
                   static_camera: bool = False) -> Path:
    """Write ``sequences`` in the FIFA layout under ``root`` (each file written atomically)."""
    root = Path(root)
    for sub in REQUIRED + ("joints_3d_gt",):
        (root / sub).mkdir(parents=True, exist_ok=True)
    for seq in sequences:
        c, o = seq.cameras, seq.observations
        R, t = (c.R[:1], c.t[:1]) if static_camera else (c.R, c.t)
        k = np.concatenate((c.dist, np.zeros((c.num_frames, 3))), axis=1)
        with atomic_path(root / "cameras" / f"{seq.name}.npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, K=c.K, k=k, R=R, t=t)
        skel3d = np.where(o.joint_valid[..., None], o.pose_3d, np.nan)
        skel2d = np.where(o.joint_valid[..., None], o.keypoints_2d, np.nan)
        for sub, arr in (("boxes", o.boxes), ("skel_2d", skel2d), ("skel_3d", skel3d)):
            _save_npy(root / sub / f"{seq.name}.npy", arr)
        if seq.joints_world_gt is not None:
            _save_npy(root / "joints_3d_gt" / f"{seq.name}.npy", seq.joints_world_gt)
    names = [s.name for s in sequences]
    listing = root / "sequences.txt"
    existing = sequence_names(root) if listing.is_file() else []
    with atomic_path(listing) as tmp:
        Path(tmp).write_text("\n".join(dict.fromkeys(existing + names)) + "\n")
    pts = pitch_points if pitch_points is not None else next(
        (s.pitch_points for s in sequences if s.pitch_points is not None), None)
    if pts is not None:
        with atomic_path(root / "pitch_points.txt") as tmp:
            np.savetxt(tmp, pts, fmt="%.4f")
    return root


def _save_npy(path: Path, arr: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, arr)


__all__ = ["is_fifa_dir", "sequence_names", "read_sequence", "read_cameras", "read_pitch_points",
           "write_fifa_dir", "StaticCameraWarning"]
