"""The FIFA Skeletal Tracking Light 2026 directory layout: reader and writer.

::

    DIR/sequences.txt              one sequence name per line
    DIR/pitch_points.txt           optional, rows "x y z" on the pitch markings
    DIR/cameras/{seq}.npz          K (T,3,3), k (T,5) = (k1,k2,p1,p2,k3), R (T|1,3,3), t (T|1,3)
    DIR/boxes/{seq}.npy            (T,N,4) XYXY pixels, NaN absent
    DIR/skel_2d/{seq}.npy          (T,N,25,2) BODY_25 pixels
    DIR/skel_3d/{seq}.npy          (T,N,25,3) metres, camera axes (any origin; re-centred)
    DIR/joints_3d_gt/{seq}.npy     optional (T,N,25,3) world metres, NaN absent

The camera files are read by :func:`fieldsdk.calibration.fifa.read_cameras` (first-frame-only
``R``/``t`` are read as a static camera, with a warning).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from fieldsdk.calibration.fifa import LOAD_ERRORS, read_cameras
from fieldsdk.core.data import MAX_FPS, Cameras, Observations, Sequence
from fieldsdk.core.errors import InputError
from fieldsdk.io.atomic import atomic_path
from fieldsdk.io.outputs import numpy_load_message

REQUIRED = ("cameras", "boxes", "skel_2d", "skel_3d")
#: the frame rate of the FIFA release, which the layout does not record
FIFA_FPS = 50.0


#: What each per-sequence file holds, for error messages.
CONTENTS = {
    "cameras": "camera .npz (K, k, R, t)",
    "boxes": "player boxes (T, N, 4) XYXY pixels",
    "skel_2d": "BODY_25 2D keypoints (T, N, 25, 2) pixels",
    "skel_3d": "BODY_25 relative 3D poses (T, N, 25, 3) metres, camera axes",
    "joints_3d_gt": "ground-truth world joints (T, N, 25, 3)",
}


def is_fifa_dir(path: Path) -> bool:
    path = Path(path)
    return path.is_dir() and ((path / "sequences.txt").is_file() or (path / "cameras").is_dir())


def sequence_names(root: Path, check_files: bool = True) -> list[str]:
    """Names listed in ``sequences.txt`` (or, without it, the camera files present).

    ``check_files``: every listed sequence must have its files (cameras, boxes, skel_2d,
    skel_3d), else an error names that sequence and its first missing file, before any
    work (or any check of an output path) is done.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("no such directory", file=str(root))
    listing = root / "sequences.txt"
    if listing.is_file():
        try:
            lines = listing.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"could not read ({exc})", file=str(listing)) from None
        names = [ln.strip() for ln in lines if ln.strip() and not ln.strip().startswith("#")]
        if not names:
            raise InputError("lists no sequence", file=str(listing))
        bad = [n for n in names if "/" in n or "\\" in n or n in (".", "..")]
        if bad:
            raise InputError(f"sequence name '{bad[0]}' holds a path separator", file=str(listing))
        names = list(dict.fromkeys(names))
        if check_files:
            for name in names:
                check_sequence_files(root, name)
        return names
    cams = root / "cameras"
    if not cams.is_dir():
        raise InputError("not a FIFA-layout directory: expected sequences.txt or cameras/", file=str(root))
    names = sorted(p.stem for p in cams.glob("*.npz"))
    if not names:
        raise InputError("holds no camera file (*.npz) and there is no sequences.txt", file=str(cams))
    return names


def _load_array(path: Path, mmap: bool = True) -> np.ndarray:
    """A numeric ``.npy`` array (no pickles), or an :class:`InputError` naming the file.

    Memory-mapped read-only by default, so that slicing frames reads only those pages;
    callers copy what they keep (:func:`read_sequence` does).
    """
    try:
        try:
            arr = np.load(path, allow_pickle=False, mmap_mode="r" if mmap else None)
        except ValueError:
            if not mmap:
                raise
            arr = np.load(path, allow_pickle=False)     # not mappable (e.g. objects): the plain load says why
    except LOAD_ERRORS as exc:
        raise InputError(numpy_load_message(exc, path, ".npy array"), file=str(path)) from None
    if not isinstance(arr, np.ndarray):
        arr.close()
        raise InputError("expected a .npy array, got an .npz archive", file=str(path))
    if arr.dtype.kind not in "biuf":
        raise InputError(f"expected a numeric array, got dtype {arr.dtype}", file=str(path))
    return arr


def _sequence_files(root: Path, name: str) -> dict[str, Path]:
    return {"cameras": root / "cameras" / f"{name}.npz",
            **{d: root / d / f"{name}.npy" for d in ("boxes", "skel_2d", "skel_3d")}}


def check_sequence_files(root: Path, name: str) -> None:
    """An :class:`InputError` naming sequence ``name`` and its first missing file, if any."""
    root = Path(root)
    files = _sequence_files(root, name)
    if not any(p.is_file() for p in files.values()):
        raise InputError(f"sequence '{name}' is listed in sequences.txt but none of its files exist "
                         f"(cameras/{name}.npz, boxes/{name}.npy, ...)", file=str(files["cameras"]))
    for sub, path in files.items():
        if not path.is_file():
            raise _missing(root, sub, name)


def _missing(root: Path, sub: str, name: str) -> InputError:
    present = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    path = root / sub / f"{name}{'.npz' if sub == 'cameras' else '.npy'}"
    hint = "" if (root / sub).is_dir() else f" (the directory has no {sub}/; it has: {', '.join(present) or 'nothing'})"
    return InputError(f"missing file: expected {CONTENTS[sub]} of sequence '{name}'{hint}", file=str(path))


def read_pitch_points(path: Path) -> np.ndarray | None:
    path = Path(path)
    if not path.is_file():
        return None
    try:
        pts = np.loadtxt(path, ndmin=2)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"expected rows of 'x y z' numbers ({exc})", file=str(path)) from None
    if pts.size and pts.shape[1] != 3:
        raise InputError(f"expected 3 columns (x y z), got {pts.shape[1]}", file=str(path))
    if not np.isfinite(pts).all():
        raise InputError(f"expected finite numbers, got NaN/inf in row {_first_bad_row(pts)}", file=str(path))
    return pts.reshape(-1, 3)


def _first_bad_row(pts: np.ndarray) -> int:
    return int(np.argmax(~np.isfinite(pts).all(-1))) + 1


def sequence_frames(root: Path, name: str) -> int:
    """Frames T of sequence ``name`` (from the ``boxes`` array's header; nothing else is read)."""
    b = _load_array(Path(root) / "boxes" / f"{name}.npy")
    if b.ndim != 3:
        raise InputError(f"expected shape (T, N, 4), got {tuple(b.shape)}", file=str(Path(root) / "boxes" / f"{name}.npy"))
    return int(b.shape[0])


def _match_cameras(path: Path, frames: int, image_size: tuple[int, int] | None) -> Cameras:
    """The cameras of a whole sequence, parsed and checked once for all the chunks read from it.

    A streamed 90-minute match reads hundreds of chunks; each would otherwise load and check
    every frame's camera again (and hold those arrays twice over while it did).
    """
    if not path.is_file():
        return read_cameras(path, frames=frames, image_size=image_size)          # its error names the file
    st = path.stat()
    return _cached_cameras(str(path.resolve()), st.st_mtime_ns, st.st_size, frames,
                           None if image_size is None else tuple(image_size))


@functools.lru_cache(maxsize=2)
def _cached_cameras(path: str, mtime_ns: int, size: int, frames: int,
                    image_size: tuple[int, int] | None) -> Cameras:
    return read_cameras(Path(path), frames=frames, image_size=image_size)


def sequence_fps(root: Path, name: str) -> float:
    """The frame rate of sequence ``name``: the ``fps`` its camera file records (:func:`write_fifa_dir`
    writes one), else the FIFA release's 50."""
    fps = clip_record(Path(root) / "cameras" / f"{name}.npz")
    return FIFA_FPS if fps is None else fps


def clip_record(cam_path: Path) -> float | None:
    """The ``fps`` a camera file records beside ``K, k, R, t`` (fieldsdk writes it, and the image
    size, which :func:`~fieldsdk.calibration.fifa.read_cameras` reads; the FIFA release has
    neither); None where absent. A damaged value is an InputError."""
    path = Path(cam_path)
    if not path.is_file():
        return None
    st = path.stat()              # a streamed match reads it once, not once per chunk
    fps = _recorded_fps(str(path.resolve()), st.st_mtime_ns, st.st_size)
    if fps is None:
        return None
    if fps.shape != () or fps.dtype.kind not in "iuf" or not 1 <= float(fps) <= MAX_FPS:
        raise InputError(f"expected a frame rate in [1, {MAX_FPS:g}], got {fps.tolist()!r}",
                         file=str(cam_path), field="fps")
    return float(fps)


@functools.lru_cache(maxsize=8)
def _recorded_fps(cam_path: str, mtime_ns: int, size: int) -> np.ndarray | None:
    try:
        with np.load(cam_path, allow_pickle=False) as z:
            return z["fps"] if "fps" in z.files else None
    except LOAD_ERRORS:
        return None                        # read_cameras names the damage


def read_sequence(root: Path, name: str, fps: float | None = None, frames: slice | None = None,
                  image_size: tuple[int, int] | None = None) -> Sequence:
    """Load sequence ``name`` from a FIFA-layout directory ``root``.

    ``frames`` (a slice) reads only those frames: the arrays are memory-mapped, so a chunk
    of a 90-minute match costs the chunk's memory, not the match's. ``fps`` None: the
    camera file's record (:func:`clip_record`; 50, the release's rate, without one). ``image_size``
    ``(width, height)``: None is the camera file's record, else the release's 1920 x 1080
    (:func:`~fieldsdk.calibration.fifa.read_cameras`).
    """
    root = Path(root)
    names = sequence_names(root, check_files=False)
    if name not in names:
        raise InputError(f"sequence '{name}' is not in this directory; available: {', '.join(names)}",
                         file=str(root))
    check_sequence_files(root, name)
    files = {d: root / d / f"{name}.npy" for d in ("boxes", "skel_2d", "skel_3d")}
    cam_path = root / "cameras" / f"{name}.npz"
    recorded_fps = clip_record(cam_path)
    size = tuple(image_size) if image_size is not None else None
    arrays = {d: _load_array(p) for d, p in files.items()}
    b = arrays["boxes"]
    if b.ndim != 3 or b.shape[-1] != 4 or b.shape[0] == 0:
        raise InputError(f"expected shape (T, N, 4) with T >= 1, got {tuple(b.shape)}", file=str(files["boxes"]))
    gt_path = root / "joints_3d_gt" / f"{name}.npy"
    gt = _load_array(gt_path) if gt_path.is_file() else None
    if frames is None:
        cameras = read_cameras(cam_path, frames=b.shape[0], image_size=size)
    else:
        # the whole clip's length is checked before a chunk is cut: a shorter array would pass as the chunk's
        for d, a in (*arrays.items(), ("joints_3d_gt", gt)):
            if a is not None and (a.ndim == 0 or a.shape[0] != b.shape[0]):
                path = gt_path if d == "joints_3d_gt" else files[d]
                raise InputError(f"has {a.shape[0] if a.ndim else 0} frames (shape {tuple(a.shape)}), the clip "
                                 f"{b.shape[0]} (boxes/{name}.npy): expected one row per frame",
                                 file=str(path))
        cameras = _match_cameras(cam_path, b.shape[0], size).slice(frames)
        arrays = {d: a[frames] for d, a in arrays.items()}
    # errors and warnings count frames from the clip's start, also when only a chunk is read
    span = (0, b.shape[0], 1) if frames is None else frames.indices(b.shape[0])
    offset, whole = span[0], span == (0, b.shape[0], 1)
    arrays = {d: np.array(a) for d, a in arrays.items()}        # a private, writable copy of just these frames
    b = arrays["boxes"]
    try:
        obs = Observations(boxes=b, keypoints_2d=arrays["skel_2d"], pose_3d=arrays["skel_3d"])
    except InputError as exc:
        field = (exc.field or "").split(".")[-1]
        sub = {"boxes": "boxes", "keypoints_2d": "skel_2d", "pose_3d": "skel_3d"}.get(field, "boxes")
        raise InputError(exc.detail, file=str(files[sub]), player=exc.player,
                         frame=None if exc.frame is None else exc.frame + offset) from None
    obs.shift_frames(offset)
    if gt is not None:
        gt = np.array(gt[frames] if frames is not None else gt)
    pp_path = root / "pitch_points.txt"
    pitch_points = read_pitch_points(pp_path)
    rate = fps if fps is not None else recorded_fps if recorded_fps is not None else FIFA_FPS
    try:
        seq = Sequence(name=name, fps=rate, cameras=cameras, observations=obs, joints_world_gt=gt,
                       pitch_points=pitch_points, source=str(root))
    except InputError as exc:
        file = {"joints_world_gt": gt_path, "pitch_points": pp_path,
                "observations.boxes": files["boxes"]}.get(exc.field or "", root)
        raise InputError(exc.detail, file=str(file), player=exc.player,
                         frame=None if exc.frame is None else exc.frame + offset) from None
    seq.observations.warn_bad_values({"boxes": str(files["boxes"]), "keypoints_2d": str(files["skel_2d"]),
                                      "pose_3d": str(files["skel_3d"])}, counted=whole)
    return seq


def write_fifa_dir(root: Path, sequences: list[Sequence], *, pitch_points: np.ndarray | None = None,
                   static_camera: bool = False) -> Path:
    """Write ``sequences`` in the FIFA layout under ``root`` (each file written atomically).

    The layout has no joint-validity array: invalid joints are NaN in ``skel_2d``; nor a frame
    rate or an image size: each sequence's go into its camera file, beside ``K, k, R, t``
    (:func:`clip_record`).
    ``static_camera`` writes ``R``, ``t`` of the first frame only (like the public release).
    """
    root = Path(root)
    for sub in REQUIRED + ("joints_3d_gt",):
        (root / sub).mkdir(parents=True, exist_ok=True)
    for seq in sequences:
        c, o = seq.cameras, seq.observations
        R, t = (c.R[:1], c.t[:1]) if static_camera else (c.R, c.t)
        k = np.concatenate((c.dist, np.zeros((c.num_frames, 3))), axis=1)
        with atomic_path(root / "cameras" / f"{seq.name}.npz") as tmp:
            with open(tmp, "wb") as fh:
                # the layout records no frame rate or image size: fieldsdk keeps them in the camera file
                np.savez(fh, K=c.K, k=k, R=R, t=t, fps=np.float64(seq.fps), image_size=np.array(c.image_size))
        # joint validity travels as NaN in skel_2d; skel_3d is kept whole, so that a joint
        # invalid in 2D (a hip, say) never takes the pose's root with it
        skel2d = np.where(o.joint_valid[..., None], o.keypoints_2d, np.nan)
        for sub, arr in (("boxes", o.boxes), ("skel_2d", skel2d), ("skel_3d", o.pose_3d)):
            _save_npy(root / sub / f"{seq.name}.npy", arr)
        if seq.joints_world_gt is not None:
            _save_npy(root / "joints_3d_gt" / f"{seq.name}.npy", seq.joints_world_gt)
    names = [s.name for s in sequences]
    listing = root / "sequences.txt"
    existing = sequence_names(root, check_files=False) if listing.is_file() else []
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


__all__ = ["is_fifa_dir", "sequence_names", "sequence_fps", "clip_record", "read_sequence", "read_pitch_points", "write_fifa_dir"]
