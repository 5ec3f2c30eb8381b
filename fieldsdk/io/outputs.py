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
import re
import zipfile
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np

from fieldsdk.core.errors import InputError
from fieldsdk.core.validity import Invalid
from fieldsdk.io.atomic import atomic_path, atomic_paths
from fieldsdk.io.result_checks import (  # noqa: F401  (re-exported)
    RESULT_ARRAYS, RESULT_FORMAT, RESULT_VERSION, _decode_metadata, _describe, check_result_arrays, check_result_metadata,
    check_result_values, numpy_load_message, sequence_name_problem, sniff_file,
)

if TYPE_CHECKING:
    from fieldsdk.result import Result

FORMATS = ("npz", "json", "fifa-submission")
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
    """JSON-safe copy: non-finite floats become None (JSON has no NaN); paths become strings, sets
    sorted lists, numpy scalars and arrays numbers and lists (what a stage's ``describe()`` may hold)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return [json_safe(v) for v in sorted(obj, key=str)]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, PurePath):
        return str(obj)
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
    twice = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if twice is not None:
        raise InputError(f"two results share a sequence name ('{twice}'); submission keys must be unique")
    bad = next((n for n in names if sequence_name_problem(n)), None)
    if bad is not None:
        raise InputError(f"sequence name {json.dumps(bad)} {sequence_name_problem(bad)}", field="sequence")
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
    """Write one result; ``format`` defaults from the suffix (``.json`` -> json, else npz).

    A ``.npz`` or ``.json`` name must match ``format``; the result's arrays are checked as the
    reader checks them (:func:`check_result_arrays`) before anything is written, so a file this
    writes can be read back."""
    path = Path(path)
    fmt = _format_of(path, format)
    suffix = path.suffix.lower()
    if format is not None and suffix in (".npz", ".json") and suffix != (".json" if fmt == "json" else ".npz"):
        raise InputError(f"a {fmt} result is not written to a {suffix} file; name it "
                         f"'{path.stem}{'.json' if fmt == 'json' else '.npz'}' or leave format out",
                         file=str(path))
    check_before_writing(result, path)
    if fmt == "fifa-submission":
        return write_fifa_submission([result], path)
    with atomic_path(path) as tmp:
        _SAVERS[fmt](result, tmp)
    return path


def check_before_writing(result: "Result", path: Path) -> None:
    """The reader's checks on ``result``'s arrays, their error saying that ``path`` was not written."""
    arrays = {k: getattr(result, k) for k in RESULT_ARRAYS}              # as held, before the on-disk casts
    arrays["metadata"] = {"player_ids": result.player_ids}
    try:
        check_result_arrays(arrays)
    except InputError as exc:
        raise InputError(f"not written: the result's arrays are inconsistent: {exc.detail}", file=str(path),
                         field=exc.field, frame=exc.frame, player=exc.player) from None


def write_results(results: Sequence["Result"], paths: Sequence[Path], format: str) -> list[Path]:
    """Write ``results[i]`` to ``paths[i]``: either every file appears or none does."""
    fmt = _format_of(Path(paths[0]) if paths else Path("x.npz"), format)
    if fmt == "fifa-submission":
        raise InputError("fifa-submission writes one file for all clips: use write_fifa_submission")
    for result, path in zip(results, paths):
        check_before_writing(result, Path(path))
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
        z = np.load(path, allow_pickle=False)
    except Exception as exc:  # any damage to the archive
        raise InputError(numpy_load_message(exc, path, "result .npz"), file=str(path)) from None
    if isinstance(z, np.ndarray):
        raise InputError(f"holds one .npy array ({_describe(z)}), not a result .npz archive (expected the "
                         "joints_world, valid, ... arrays `fieldsdk run` writes)", file=str(path))
    try:
        with z:
            out = {k: z[k] for k in z.files if k != "metadata"}
            raw = z["metadata"] if "metadata" in z.files else None
    except Exception as exc:  # any damage to the archive
        raise InputError(numpy_load_message(exc, path, "result .npz"), file=str(path)) from None
    out["metadata"] = {} if raw is None else _decode_metadata(raw, str(path))
    check_result_metadata(out["metadata"], str(path))
    return out


#: metadata keys that are the file's own, not the run's (dropped when a Result is rebuilt)
FILE_KEYS = ("format", "version", "sequence", "fps", "player_ids", "invalid_reason_codes", "summary")


def read_submission(path: Path) -> dict[str, np.ndarray]:
    """``{sequence: (N, T, 15, 3) float32}`` of a ``submission.npz``."""
    with np.load(Path(path), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def attach_ground_truth(result: "Result", sequence, result_file: str | Path | None = None,
                        clip: str | Path | None = None) -> "Result":
    """``result`` with the ground truth (and player ids) of ``sequence``, checking they belong together:
    the same frames and tracks, the same sequence name and (where both have them) the same player ids.

    ``result_file`` and ``clip`` (default the sequence's source) name where each came from in the error."""
    T, N = sequence.observations.shape
    file = None if result_file is None else str(result_file)
    source = clip if clip is not None else getattr(sequence, "source", None)
    of = f" of {source}" if source is not None else ""
    if tuple(result.valid.shape) != (T, N):
        raise InputError(f"result '{result.sequence}' has {result.valid.shape[0]} frames x "
                         f"{result.valid.shape[1]} tracks, sequence '{sequence.name}'{of} {T} x {N}: they do "
                         "not belong together (pass the clip the result was made from)", file=file, field="sequence")
    if result.sequence and sequence.name and result.sequence != sequence.name:
        held = f" {source}" if source is not None else ""
        raise InputError(f"the result is of sequence '{result.sequence}', the clip{held} "
                         f"holds '{sequence.name}': they do not belong together (pass the clip the result was made "
                         "from; clips of one broadcast often have the same frames and tracks, so the names decide)",
                         file=file, field="sequence")
    if abs(float(result.fps) - float(sequence.fps)) > 1e-6 * float(sequence.fps):
        raise InputError(f"the result was made at {result.fps:g} fps, the clip{f' {clip}' if clip is not None else ''} "
                         f"is read at {sequence.fps:g} fps: speeds and accelerations would be scored on another "
                         "time base (read the clip as the run did, e.g. --pose-source-opt fps=...)",
                         file=file, field="fps")
    # a player-frame without a box has no answer: where the two disagree on that, they are other clips
    absent = np.asarray(result.invalid_reason) == Invalid.ABSENT
    present = np.asarray(sequence.observations.present)
    other = (np.asarray(result.valid) & ~present) | (absent & present)
    if other.any():
        f, p = (int(i[0]) for i in np.nonzero(other))
        how = ("absent in the result, a box in the clip" if present[f, p] else
               "answered in the result, no box in the clip")
        raise InputError(f"the result and sequence '{sequence.name}' disagree on which players are in the picture "
                         f"in {int(other.sum())} player-frames (the first: frame {f}, track {p}: {how}): they do not "
                         "belong together (pass the clip the result was made from)", file=file, field="valid")
    if result.player_ids and sequence.player_ids and list(result.player_ids) != list(sequence.player_ids):
        n = next(i for i, (a, b) in enumerate(zip(result.player_ids, sequence.player_ids)) if a != b)
        raise InputError(f"track {n} is player '{result.player_ids[n]}' in the result, '{sequence.player_ids[n]}' in "
                         f"sequence '{sequence.name}'{of}: the tracks are not the same players (pass the clip the "
                         "result was made from)", file=file, field="player_ids")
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
    """True for a result ``.npz`` or ``.json`` (by name and content), False for clips (video.json, FIFA dirs)."""
    path = Path(path)
    if path.is_file() and path.suffix.lower() == ".json":
        with open(path, "rb") as fh:           # the document names its format first (write_json)
            head = fh.read(256).decode("utf-8", "replace")
        return re.match(r'\s*\{\s*"format"\s*:\s*"' + re.escape(RESULT_FORMAT) + '"', head) is not None
    if not (path.is_file() and path.suffix.lower() == ".npz"):
        return False
    with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:     # fh closes even if np.load fails
        return "joints_world" in z.files


__all__ = ["FORMATS", "result_arrays", "result_metadata", "write_npz", "write_json",
           "write_fifa_submission", "write_result", "write_results", "read_result_npz",
           "read_submission", "FILE_KEYS", "RESULT_ARRAYS", "attach_ground_truth", "is_result_file",
           "check_result_arrays", "check_result_metadata", "check_result_values", "sequence_name_problem",
           "numpy_load_message", "sniff_file"]
