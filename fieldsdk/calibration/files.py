"""Calibration files located and parsed: homography stacks and SoccerNet camera JSON.

Homographies (template plane -> image); ``path`` is a file, or a directory holding
``{sequence}.json|.npy|.txt``:

* ``.npy``: ``(3, 3)`` (one homography for every frame) or ``(T, 3, 3)``;
* ``.txt``: three rows of three numbers (one homography) or one row of nine per frame;
* ``.json``: a 3x3 nested list, a list of them, ``{"homography": ...}``,
  ``{"homographies": [...]}``, or an object keyed by frame number. Beside
  ``homography``/``homographies`` the object may describe itself with the keys of
  :data:`FILE_SETTINGS` (``units``, ``origin``, ``y_axis``, ``x_axis``, ``length``, ``width``,
  ``homography_image_size``, ``principal_point``).

SoccerNet (sn-calibration) cameras; ``path`` is

* a ``.json`` file holding one camera object (a static camera, repeated for every frame),
  a list of camera objects (one per frame), or an object mapping frame numbers to camera
  objects (``{"0": {...}, "1": {...}}``, also under a ``"cameras"`` key);
* a directory holding ``{sequence}.json`` or ``{sequence}/``, or directly one JSON file per
  frame (ordered by the last number in the file name, e.g. ``camera_000123.json``).
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from fieldsdk.calibration.soccernet import REQUIRED_KEYS
from fieldsdk.core.errors import PICKLE_MESSAGE, InputError, is_pickle_error

SUFFIXES = (".json", ".npy", ".txt")


def _as_stack(a: Any, file: str) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("expected numbers in 3x3 homographies", file=file) from None
    if arr.shape == (3, 3):
        return arr[None]
    if arr.ndim == 3 and arr.shape[1:] == (3, 3):
        return arr
    if arr.ndim == 2 and arr.shape[1] == 9:
        return arr.reshape(-1, 3, 3)
    raise InputError(f"expected a (3, 3) homography or (T, 3, 3) homographies, got shape {arr.shape}",
                     file=file)


#: keys a homography JSON document may carry to describe its template and image
FILE_SETTINGS = ("units", "origin", "y_axis", "x_axis", "length", "width", "homography_image_size",
                 "principal_point")


def read_homographies(path: Path) -> np.ndarray:
    """``(T, 3, 3)`` homographies (``T = 1`` for a single one) from a .json, .npy or .txt file."""
    return read_homography_file(path)[0]


def read_homography_file(path: Path) -> tuple[np.ndarray, dict[str, Any]]:
    """Homographies ``(T, 3, 3)`` and the settings a JSON document carries (see :data:`FILE_SETTINGS`)."""
    path, file = Path(path), str(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            return _as_stack(np.load(path, allow_pickle=False), file), {}
        if suffix == ".txt":
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)        # numpy's "input contained no data"
                rows = np.loadtxt(path, ndmin=2)
            if rows.size == 0:
                raise InputError("holds no numbers; expected 9 per homography (a 3x3 per 3 rows, or 9 per row)",
                                 file=file)
            return _as_stack(rows, file), {}
        if suffix == ".json":
            doc = json.loads(path.read_text())
        else:
            raise InputError(f"unknown homography file type '{suffix}'; expected {', '.join(SUFFIXES)}",
                             file=file)
    except (OSError, ValueError) as exc:
        if isinstance(exc, json.JSONDecodeError):
            raise InputError(f"invalid JSON at line {exc.lineno}: {exc.msg}", file=file) from None
        if is_pickle_error(exc):
            raise InputError(PICKLE_MESSAGE, file=file) from None
        raise InputError(f"cannot read homographies ({exc})", file=file) from None
    if isinstance(doc, dict):
        settings = {k: doc[k] for k in FILE_SETTINGS if k in doc}
        for key in ("homographies", "homography"):
            if key in doc:
                return _as_stack(doc[key], file), settings
        try:
            keyed = {int(k): v for k, v in doc.items()}
        except ValueError:
            raise InputError("expected 'homography', 'homographies' or frame-number keys, got "
                             f"{sorted(doc)[:5]}", file=file) from None
        missing = sorted(set(range(max(keyed) + 1)) - set(keyed))
        if missing:
            raise InputError("no homography for this frame", file=file, frame=missing[0])
        return np.concatenate([_as_stack(keyed[i], file) for i in range(len(keyed))]), {}
    return _as_stack(doc, file), {}


def resolve_homography_file(path: Path, sequence_name: str) -> Path:
    """``path`` itself, or the ``{sequence}.json|.npy|.txt`` a directory ``path`` holds."""
    path = Path(path)
    if path.is_dir():
        for s in SUFFIXES:
            if (path / f"{sequence_name}{s}").is_file():
                return path / f"{sequence_name}{s}"
        raise InputError(f"holds no {sequence_name}{{{','.join(SUFFIXES)}}}", file=str(path))
    if not path.exists():
        raise InputError("no such file or directory", file=str(path))
    return path


# -- SoccerNet camera JSON -------------------------------------------------------------------------
_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read ({exc})", file=str(path)) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}",
                         file=str(path)) from None


def _frames_from_object(doc: Any, frames: int, file: str) -> list[dict]:
    if isinstance(doc, dict) and "cameras" in doc:
        doc = doc["cameras"]
    if isinstance(doc, dict) and all(k in doc for k in REQUIRED_KEYS[:3]):
        return [doc] * frames
    if isinstance(doc, list):
        cams = doc
    elif isinstance(doc, dict):
        try:
            keyed = {int(k): v for k, v in doc.items()}
        except ValueError:
            raise InputError("expected a camera object, a list of them, or an object keyed by frame "
                             f"number; got keys {sorted(doc)[:5]}", file=file) from None
        missing = sorted(set(range(frames)) - set(keyed))
        if missing:
            raise InputError(f"no camera for frame {missing[0]} ({len(missing)} frames missing); "
                             f"expected frames 0..{frames - 1}", file=file, frame=missing[0])
        cams = [keyed[i] for i in range(frames)]
    else:
        raise InputError(f"expected a camera object or a list of them, got {type(doc).__name__}", file=file)
    if len(cams) != frames:
        raise InputError(f"holds {len(cams)} cameras, the sequence has {frames} frames; expected one "
                         "camera per frame (or a single static camera)", file=file)
    return cams


def read_soccernet_cameras(path: Path, sequence_name: str, frames: int) -> tuple[list[dict], str]:
    """Per-frame camera dicts for ``frames`` frames, and the file they came from."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or directory", file=str(path))
    if path.is_dir():
        if (path / f"{sequence_name}.json").is_file():
            path = path / f"{sequence_name}.json"
        elif (path / sequence_name).is_dir():
            path = path / sequence_name
    if path.is_file():
        return _frames_from_object(_load_json(path), frames, str(path)), str(path)
    files = sorted(path.glob("*.json"))
    if not files:
        raise InputError(f"holds no {sequence_name}.json, {sequence_name}/ or per-frame .json files",
                         file=str(path))
    numbered = []
    for f in files:
        m = _NUMBER.search(f.stem)
        if m is None:
            raise InputError("per-frame camera files need a frame number in their name "
                             "(e.g. camera_000123.json)", file=str(f))
        numbered.append((int(m.group(1)), f))
    numbered.sort()
    if len(numbered) != frames:
        raise InputError(f"holds {len(numbered)} camera files, the sequence has {frames} frames",
                         file=str(path))
    return [_load_json(f) for _, f in numbered], str(path)
