"""Result writers: ``.npz``, ``.json`` and the FIFA challenge ``submission.npz``. All atomic.

A result ``.npz`` holds ``joints_world`` ``(T, N, 25, 3)`` float32 (NaN where invalid),
``root_cam`` and ``root_init_cam`` ``(T, N, 3)`` float32, ``valid`` ``(T, N)`` bool,
``invalid_reason`` ``(T, N)`` uint8 and ``metadata``: a JSON string with the sequence,
fps, player ids, the plugins used (name, package, version, config), the fieldsdk version,
the reason-code legend and the run summary. ``.json`` holds the same as one document.
No pickles anywhere: read with :func:`read_result_npz` (or :func:`fieldsdk.result.read_result`,
which also checks every array's shape against the others: :func:`check_result_arrays`). A file
whose metadata records a newer format ``version`` than :data:`RESULT_VERSION` is refused.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np

from fieldsdk import __version__
from fieldsdk.core.errors import InputError, load_error_message
from fieldsdk.core.joints import NUM_JOINTS
from fieldsdk.core.validity import Invalid
from fieldsdk.io.atomic import atomic_path, atomic_paths

if TYPE_CHECKING:
    from fieldsdk.result import Result

FORMATS = ("npz", "json", "fifa-submission")
RESULT_FORMAT = "fieldsdk.result"
RESULT_VERSION = 1
SUFFIX = {"npz": ".npz", "json": ".json", "fifa-submission": ".npz"}


def _nan_to_none(a: np.ndarray):
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(a), np.round(a, 5), None).tolist()


def result_arrays(result: "Result") -> dict[str, np.ndarray]:
    """The arrays a result file stores, with their on-disk dtypes."""
    return {
        "joints_world": np.asarray(result.joints_world, dtype=np.float32),
        "root_cam": np.asarray(result.root_cam, dtype=np.float32),
        "root_init_cam": np.asarray(result.root_init_cam, dtype=np.float32),
        "valid": np.asarray(result.valid, dtype=bool),
        "invalid_reason": np.asarray(result.invalid_reason, dtype=np.uint8),
    }


def json_safe(obj: Any) -> Any:
    """JSON-safe copy: non-finite floats become None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    return obj


def result_metadata(result: "Result") -> dict[str, Any]:
    """Everything but the arrays: sequence, plugins and versions, reason codes, summary."""
    return json_safe({"format": RESULT_FORMAT, "version": RESULT_VERSION, "sequence": result.sequence,
                   "fps": result.fps, "player_ids": result.player_ids, **result.metadata,
                   "invalid_reason_codes": {str(int(c)): c.name for c in Invalid},
                   "summary": result.summary()})


def _save_npz(result: "Result", path: str) -> None:
    meta = json.dumps(result_metadata(result), allow_nan=False)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **result_arrays(result), metadata=np.array(meta))


def _save_json(result: "Result", path: str) -> None:
    doc = {**result_metadata(result),
           **{k: (_nan_to_none(v) if v.dtype.kind == "f" else v.tolist())
              for k, v in result_arrays(result).items()}}
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, separators=(",", ":"), allow_nan=False)


def _save_submission(results: Sequence["Result"], path: str) -> None:
    names = [r.sequence for r in results]
    if len(set(names)) != len(names):
        raise InputError(f"two results share a sequence name ({names}); submission keys must be unique")
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **{r.sequence: r.fifa_submission() for r in results})


_SAVERS = {"npz": _save_npz, "json": _save_json}


def _format_of(path: Path, format: str | None) -> str:
    fmt = format or ("json" if path.suffix.lower() == ".json" else "npz")
    if fmt not in FORMATS:
        raise InputError(f"unknown output format '{fmt}'; expected one of {', '.join(FORMATS)}")
    return fmt


def write_npz(result: "Result", path: Path) -> Path:
    with atomic_path(path) as tmp:
        _save_npz(result, tmp)
    return Path(path)


def write_json(result: "Result", path: Path) -> Path:
    with atomic_path(path) as tmp:
        _save_json(result, tmp)
    return Path(path)


def write_fifa_submission(results: Iterable["Result"], path: Path) -> Path:
    """One ``(N, T, 15, 3)`` float32 array per clip, keyed by sequence name (NaN where invalid)."""
    with atomic_path(path) as tmp:
        _save_submission(list(results), tmp)
    return Path(path)


def write_result(result: "Result", path: Path, format: str | None = None) -> Path:
    """Write one result; ``format`` defaults from the suffix (``.json`` -> json, else npz)."""
    path = Path(path)
    fmt = _format_of(path, format)
    if fmt == "fifa-submission":
        return write_fifa_submission([result], path)
    with atomic_path(path) as tmp:
        _SAVERS[fmt](result, tmp)
    return path


def write_results(results: Sequence["Result"], paths: Sequence[Path], format: str) -> list[Path]:
    """Write ``results[i]`` to ``paths[i]``: either every file appears or none does."""
    fmt = _format_of(Path(paths[0]) if paths else Path("x.npz"), format)
    if fmt == "fifa-submission":
        raise InputError("fifa-submission writes one file for all clips: use write_fifa_submission")
    with atomic_paths(paths) as tmps:
        for result, tmp in zip(results, tmps):
            _SAVERS[fmt](result, tmp)
    return [Path(p) for p in paths]


def read_result_npz(path: Path) -> dict:
    """Arrays and decoded metadata of a result ``.npz`` (no pickles).

    The metadata must be the JSON object fieldsdk writes, of a format version this fieldsdk
    reads (:func:`check_result_metadata`); the arrays are checked by :func:`check_result_arrays`
    (``read_result`` does both).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files if k != "metadata"}
            raw = z["metadata"] if "metadata" in z.files else None
    except Exception as exc:  # any damage to the archive
        raise InputError(load_error_message(exc, "result .npz"), file=str(path)) from None
    out["metadata"] = {} if raw is None else _decode_metadata(raw, str(path))
    check_result_metadata(out["metadata"], str(path))
    return out


def _decode_metadata(raw: np.ndarray, file: str) -> dict:
    if raw.shape != () or raw.dtype.kind not in "US":
        raise InputError(f"expected one JSON text (a 0-d string array), found {_describe(raw)}",
                         file=file, field="metadata")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}); expected the "
                         "JSON object fieldsdk writes", file=file, field="metadata") from None
    if not isinstance(meta, dict):
        raise InputError(f"expected a JSON object, found a JSON {_json_kind(meta)}", file=file, field="metadata")
    return meta


def _json_kind(value: Any) -> str:
    return {list: "array", str: "string", bool: "boolean", type(None): "null"}.get(
        type(value), "number" if isinstance(value, (int, float)) else type(value).__name__)


def _shape_text(shape: Sequence) -> str:
    return "(" + ", ".join(str(int(d)) if not isinstance(d, str) else d for d in shape) + ")"


def _describe(a: np.ndarray) -> str:
    kind = {"U": "text", "S": "bytes", "b": "booleans", "O": "Python objects", "V": "raw records"}.get(
        a.dtype.kind, a.dtype.name)
    return f"{kind} of shape {_shape_text(a.shape)}"


def check_result_metadata(meta: dict, file: str | None = None) -> None:
    """Refuse metadata of another format, of a newer format version than :data:`RESULT_VERSION`,
    or whose ``sequence``, ``fps`` or ``player_ids`` have the wrong type."""
    fmt = meta.get("format")
    if fmt is not None and fmt != RESULT_FORMAT:
        raise InputError(f"format is '{fmt}', expected '{RESULT_FORMAT}': not a fieldsdk result",
                         file=file, field="metadata.format")
    version = meta.get("version")
    if version is not None:
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise InputError(f"expected a format version number (1 to {RESULT_VERSION}), found "
                             f"{json.dumps(version)}", file=file, field="metadata.version")
        if version > RESULT_VERSION:
            by = meta.get("fieldsdk_version")
            raise InputError(f"result format version {version} is newer than this fieldsdk ({__version__}) reads "
                             f"(version {RESULT_VERSION} or older){f'; the file says fieldsdk {by} wrote it' if by else ''}"
                             ": upgrade fieldsdk to read it", file=file, field="metadata.version")
    seq = meta.get("sequence")
    if seq is not None and not isinstance(seq, str):
        raise InputError(f"expected the sequence name as a string, found a JSON {_json_kind(seq)}",
                         file=file, field="metadata.sequence")
    fps = meta.get("fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float))
                            or not np.isfinite(fps) or fps <= 0):
        raise InputError(f"expected a positive frame rate, found {json.dumps(fps)}", file=file,
                         field="metadata.fps")
    ids = meta.get("player_ids")
    if ids is not None and (not isinstance(ids, list) or not all(isinstance(i, str) for i in ids)):
        raise InputError("expected a list of player id strings (one per track)", file=file,
                         field="metadata.player_ids")


def check_result_arrays(arrays: dict, file: str | None = None) -> None:
    """Check that ``arrays`` (and ``arrays["metadata"]`` when present) are a result's:
    ``joints_world`` ``(T, N, 25, 3)`` floats, ``root_cam`` and ``root_init_cam`` ``(T, N, 3)``
    floats, ``valid`` ``(T, N)`` booleans, ``invalid_reason`` ``(T, N)`` known reason codes and
    ``player_ids`` N of them. Raises :class:`InputError` naming the file, the array, and the
    shape expected and found."""
    missing = [k for k in RESULT_ARRAYS if k not in arrays]
    if missing:
        raise InputError(f"not a fieldsdk result: missing arrays {', '.join(missing)}", file=file)
    jw = np.asarray(arrays["joints_world"])
    if jw.ndim != 4 or jw.shape[2:] != (NUM_JOINTS, 3):
        raise InputError(f"expected shape (T, N, {NUM_JOINTS}, 3) (frames, tracks, BODY_25 joints, xyz), "
                         f"found {_shape_text(jw.shape)}", file=file, field="joints_world")
    T, N = jw.shape[:2]
    expected = {"root_cam": (T, N, 3), "root_init_cam": (T, N, 3), "valid": (T, N), "invalid_reason": (T, N)}
    for key, shape in expected.items():
        a = np.asarray(arrays[key])
        if a.shape != shape:
            names = ("T", "N", "3")[:len(shape)]
            raise InputError(f"expected shape {_shape_text(names)} = {_shape_text(shape)} to match joints_world's "
                             f"{T} frames x {N} tracks, found {_shape_text(a.shape)}", file=file, field=key)
    for key in ("joints_world", "root_cam", "root_init_cam"):
        a = np.asarray(arrays[key])
        if a.dtype.kind != "f":
            raise InputError(f"expected floating-point numbers (metres), found {_describe(a)}", file=file, field=key)
    valid = np.asarray(arrays["valid"])
    if valid.dtype.kind != "b" and not (valid.dtype.kind in "iu" and np.isin(valid, (0, 1)).all()):
        raise InputError(f"expected booleans (or 0/1), found {_describe(valid)}", file=file, field="valid")
    reason = np.asarray(arrays["invalid_reason"])
    if reason.dtype.kind not in "iub":
        raise InputError(f"expected integer reason codes, found {_describe(reason)}", file=file,
                         field="invalid_reason")
    bad = ~np.isin(reason, [int(c) for c in Invalid])
    if bad.any():
        f, n = (int(i) for i in np.argwhere(bad)[0])
        raise InputError(f"unknown reason code {int(reason[f, n])}; expected one of 0 to {max(map(int, Invalid))} "
                         f"(fieldsdk.core.validity.Invalid)", file=file, field="invalid_reason", frame=f, player=n)
    ids = (arrays.get("metadata") or {}).get("player_ids")
    if ids is not None and len(ids) != N:
        raise InputError(f"expected {N} player ids (one per track of joints_world), found {len(ids)}",
                         file=file, field="metadata.player_ids")


#: metadata keys that are the file's own, not the run's (dropped when a Result is rebuilt)
FILE_KEYS = ("format", "version", "sequence", "fps", "player_ids", "invalid_reason_codes", "summary")
RESULT_ARRAYS = ("joints_world", "root_cam", "root_init_cam", "valid", "invalid_reason")


def read_submission(path: Path) -> dict[str, np.ndarray]:
    """``{sequence: (N, T, 15, 3) float32}`` of a ``submission.npz``."""
    with np.load(Path(path), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def attach_ground_truth(result: "Result", sequence) -> "Result":
    """``result`` with the ground truth (and player ids) of ``sequence``, checking they belong together."""
    T, N = sequence.observations.shape
    if tuple(result.valid.shape) != (T, N):
        raise InputError(f"result '{result.sequence}' has {result.valid.shape[0]} frames x "
                         f"{result.valid.shape[1]} tracks, sequence '{sequence.name}' {T} x {N}: they do "
                         "not belong together", field="sequence")
    return result.model_copy(update={"joints_world_gt": sequence.joints_world_gt,
                                     "player_ids": result.player_ids or sequence.player_ids})


def read_result_metadata(path: str | Path) -> dict[str, Any] | None:
    """The decoded ``metadata`` of a result ``.npz``, without reading its arrays (None when the file is
    unreadable or holds none)."""
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            return json.loads(str(z["metadata"])) if "metadata" in z.files else None
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None


def is_result_file(path: str | Path) -> bool:
    """True for a result ``.npz`` (by name and content), False for clips (video.json, FIFA dirs)."""
    path = Path(path)
    if not (path.is_file() and path.suffix.lower() == ".npz"):
        return False
    with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:     # fh closes even if np.load fails
        return "joints_world" in z.files


__all__ = ["FORMATS", "result_arrays", "result_metadata", "write_npz", "write_json",
           "write_fifa_submission", "write_result", "write_results", "read_result_npz",
           "read_submission", "FILE_KEYS", "RESULT_ARRAYS", "attach_ground_truth", "is_result_file",
           "check_result_arrays", "check_result_metadata"]
