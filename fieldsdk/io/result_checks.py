"""Checks of a result file's contents: what ``fieldsdk run`` writes, and nothing it never writes.

:func:`check_result_metadata` (format, version, sequence name, fps, player ids),
:func:`check_result_arrays` (every array's shape and dtype against ``joints_world``'s) and
:func:`check_result_values` (no inf, valid rows with a root and reason 0, invalid rows without
joints) raise one-line :class:`~fieldsdk.core.errors.InputError` s naming the file, the array and
the first offending frame and player; :func:`numpy_load_message` says what a file that numpy
could not read holds instead.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from fieldsdk import __version__
from fieldsdk.core.data import is_safe_sequence_name, pose_root
from fieldsdk.core.errors import InputError, is_pickle_error, load_error_message
from fieldsdk.core.joints import BODY25_NAMES, NUM_JOINTS
from fieldsdk.core.validity import Invalid

RESULT_FORMAT = "fieldsdk.result"
RESULT_VERSION = 1
RESULT_ARRAYS = ("joints_world", "root_cam", "root_init_cam", "valid", "invalid_reason")


#: the first bytes of a pickle (protocol 2 and later start with the PROTO opcode 0x80)
_PICKLE_START = b"\x80"


def sniff_file(path: str | Path, size: int = 64) -> str:
    """What a file that numpy could not read starts with, for error messages: ``"an empty file"``,
    ``"a pickle"`` (the 0x80 protocol byte), ``"text starting '...'"`` or ``"unknown bytes (0x...)"``."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(size)
    except OSError:
        return "unreadable data"
    if not head:
        return "an empty file"
    if head.startswith(_PICKLE_START):
        return "a pickle"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        try:
            text = head[:-3].decode("utf-8") if len(head) == size else None
        except UnicodeDecodeError:
            text = None
    if text is not None and text and all(ch.isprintable() or ch in "\t\r\n" for ch in text):
        first = " ".join(text.split())[:24]
        kind = "JSON text" if first[:1] in "{[" else "text"
        return f"{kind} starting '{first}'"
    return f"unknown bytes (starting 0x{head[:8].hex()})"


def numpy_load_message(exc: BaseException, path: str | Path, what: str) -> str:
    """:func:`~fieldsdk.core.errors.load_error_message`, saying what the file holds where numpy found
    neither .npy nor .npz data (numpy then guesses a pickle; fieldsdk says so only for a pickle's bytes)."""
    if is_pickle_error(exc) and "Object arrays" not in str(exc):
        found = sniff_file(path)
        if found == "a pickle":
            return f"not a readable {what}: a Python pickle, not .npy/.npz data; fieldsdk never loads pickles"
        return f"not a readable {what}: found {found}, not .npy/.npz data"
    if isinstance(exc, EOFError) and sniff_file(path) == "an empty file":
        return f"not a readable {what}: the file is empty"
    return load_error_message(exc, what)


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


def sequence_name_problem(name: str) -> str | None:
    """What is wrong with a sequence name under the rule :class:`~fieldsdk.core.data.Sequence` applies
    (non-empty, no path separator or NUL, not ``.`` or ``..``), or None when it is fine."""
    if not is_safe_sequence_name(name):
        return ("is refused: expected a non-empty name without a path separator ('/' or '\\'), "
                "NUL, '.' or '..' (it names output files and submission keys), as video.json requires")
    return None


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
    problem = None if seq is None else sequence_name_problem(seq)
    if problem:
        raise InputError(f"sequence name {json.dumps(seq)} {problem}", file=file, field="metadata.sequence")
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
    check_result_values(arrays, file)


def _first(mask: np.ndarray) -> tuple[int, int]:
    """(frame, player) of the first True of a ``(T, N, ...)`` mask."""
    f, n = (int(i) for i in np.argwhere(mask)[0][:2])
    return f, n


def check_result_values(arrays: dict, file: str | None = None) -> None:
    """Refuse values ``fieldsdk run`` never writes (arrays of the right shapes and types, see
    :func:`check_result_arrays`): an infinity anywhere; a valid player-frame without a root (every
    joint NaN, or both hips and MidHip NaN); an invalid one with a finite joint; ``invalid_reason``
    0 (OK) where ``valid`` is False, or a reason where it is True. Names the first offender's frame
    and player (a valid player-frame may miss some joints: NaN where the relative pose had none)."""
    for key in ("joints_world", "root_cam", "root_init_cam"):
        a = np.asarray(arrays[key])
        inf = np.isinf(a)
        if inf.any():
            f, n = _first(inf)
            where = np.argwhere(inf)[0]
            what = f"joint {int(where[2])} ({BODY25_NAMES[int(where[2])]}) " if key == "joints_world" else ""
            raise InputError(f"{what}holds {float(a[tuple(where)]):g}; expected finite metres (or NaN where there "
                             "is no answer)", file=file, field=key, frame=f, player=n)
    valid = np.asarray(arrays["valid"]).astype(bool)
    reason = np.asarray(arrays["invalid_reason"]).astype(np.int64)
    bad = valid & (reason != int(Invalid.OK))
    if bad.any():
        f, n = _first(bad)
        raise InputError(f"the player-frame is valid but its reason code is {int(reason[f, n])} "
                         f"({Invalid(int(reason[f, n])).name}); expected 0 (OK) where valid is True",
                         file=file, field="invalid_reason", frame=f, player=n)
    bad = ~valid & (reason == int(Invalid.OK))
    if bad.any():
        f, n = _first(bad)
        raise InputError("the player-frame is invalid but its reason code is 0 (OK); expected the code of why "
                         "it has no answer (1 or more) where valid is False", file=file, field="invalid_reason",
                         frame=f, player=n)
    jw = np.asarray(arrays["joints_world"])
    finite = np.isfinite(jw).all(-1)                                   # (T, N, 25)
    bad = ~valid & finite.any(-1)
    if bad.any():
        f, n = _first(bad)
        raise InputError(f"the player-frame is invalid (reason {Invalid(int(reason[f, n])).name}) but holds "
                         f"{int(finite[f, n].sum())} finite joints; expected NaN joints where valid is False",
                         file=file, field="joints_world", frame=f, player=n)
    no_root = valid & ~np.isfinite(pose_root(jw)).all(-1)
    if no_root.any():
        f, n = _first(no_root)
        what = ("every joint is NaN" if not finite[f, n].any() else
                "its hips and MidHip are NaN (no root)")
        raise InputError(f"the player-frame is valid but {what}; expected a skeleton with a finite root "
                         "(hip midpoint or MidHip) where valid is True", file=file, field="joints_world",
                         frame=f, player=n)
