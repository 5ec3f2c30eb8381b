"""Result writers: ``.npz``, ``.json`` and the FIFA challenge ``submission.npz``. All atomic."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from ..errors import InputError
from .atomic import atomic_path

if TYPE_CHECKING:
    from ..result import Result

FORMATS = ("npz", "json", "fifa-submission")


def _nan_to_none(a: np.ndarray):
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(a), np.round(a, 5), None).tolist()


def result_arrays(result: "Result") -> dict[str, np.ndarray]:
    return {
        "joints_world": result.joints_world.astype(np.float32),
        "root_cam": result.root_cam.astype(np.float32),
        "root_init_cam": result.root_init_cam.astype(np.float32),
        "valid": result.valid.astype(bool),
        "invalid_reason": result.invalid_reason.astype(np.uint8),
    }


def write_npz(result: "Result", path: Path) -> Path:
    meta = json.dumps({"sequence": result.sequence, "fps": result.fps, "player_ids": result.player_ids,
                       **result.metadata, "summary": result.summary()})
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **result_arrays(result), metadata=np.array(meta))
    return path


def write_json(result: "Result", path: Path) -> Path:
    doc = {"sequence": result.sequence, "fps": result.fps, "player_ids": result.player_ids,
           "metadata": result.metadata, "summary": result.summary(),
           **{k: (_nan_to_none(v) if v.dtype.kind == "f" else v.tolist())
              for k, v in result_arrays(result).items()}}
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            json.dump(doc, fh, separators=(",", ":"))
    return path


def write_fifa_submission(results: Iterable["Result"], path: Path) -> Path:
    """One ``(N, T, 15, 3)`` float32 array per clip, keyed by sequence name."""
    arrays = {r.sequence: r.fifa_submission() for r in results}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return path


def write_result(result: "Result", path: Path, format: str | None = None) -> Path:
    fmt = format or {".json": "json"}.get(path.suffix.lower(), "npz")
    if fmt == "npz":
        return write_npz(result, path)
    if fmt == "json":
        return write_json(result, path)
    if fmt == "fifa-submission":
        return write_fifa_submission([result], path)
    raise InputError(f"unknown output format '{fmt}'; expected one of {', '.join(FORMATS)}")


def read_result_npz(path: Path) -> dict:
    """Arrays and decoded metadata of a result ``.npz`` (no pickles)."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files if k != "metadata"}
        out["metadata"] = json.loads(str(z["metadata"])) if "metadata" in z.files else {}
    return out
