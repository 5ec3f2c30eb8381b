"""The tidy long table: one row per (sequence, frame, player, joint).

Columns (metres in the pitch frame: origin at the centre, x along the length, y across,
away from the main camera, z up):

====================  =======  ==========================================================
``sequence``          str      sequence name
``frame``             int32    frame index
``time``              float64  seconds from the first frame (``frame / fps``)
``track``             int32    player track index
``player``            str      player id (the track index when the input had none)
``joint``             str      BODY_25 joint name
``joint_index``       int8     BODY_25 index
``x``, ``y``, ``z``   float32  world position, NaN where the player-frame is invalid
``valid``             bool     the player-frame has an answer
``invalid_reason``    str      :class:`~fieldsdk.core.validity.Invalid` name (``OK`` when valid)
``root_error``        float32  hip-midpoint distance to ground truth (m), NaN without it
``joint_error``       float32  this joint's distance to ground truth (m), NaN without it
====================  =======  ==========================================================

Player-frames where the track is absent (no box) are left out unless ``include_absent``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from fieldsdk.core.errors import InputError
from fieldsdk.io.atomic import atomic_path
from fieldsdk.core.joints import BODY25_NAMES, NUM_JOINTS
from fieldsdk.evaluation.metrics import joint_errors, root_errors
from fieldsdk.core.validity import Invalid
from fieldsdk.export._optional import require
from fieldsdk.export.names import check_suffix, check_unique_sequences

if TYPE_CHECKING:
    import pandas as pd

    from fieldsdk.result import Result

COLUMNS = ("sequence", "frame", "time", "track", "player", "joint", "joint_index", "x", "y", "z",
           "valid", "invalid_reason", "root_error", "joint_error")


def player_names(result: "Result") -> list[str]:
    """Player ids of the result's tracks (the track index as text where it has none)."""
    N = result.valid.shape[1]
    return list(result.player_ids) if result.player_ids is not None else [str(n) for n in range(N)]


def to_columns(result: "Result", include_absent: bool = False) -> dict[str, np.ndarray]:
    """The tidy table of one result as plain numpy columns (no pandas needed)."""
    J = NUM_JOINTS
    jw = np.asarray(result.joints_world, dtype=np.float32)
    T, N = result.valid.shape
    code = np.asarray(result.invalid_reason, dtype=np.uint8)
    keep = np.ones((T, N), bool) if include_absent else code != int(Invalid.ABSENT)
    f_idx, n_idx = np.nonzero(keep)                           # row-major: frame, then track
    rows = len(f_idx)
    frame = np.repeat(f_idx, J).astype(np.int32)
    track = np.repeat(n_idx, J).astype(np.int32)
    joint = np.tile(np.arange(J, dtype=np.int8), rows)
    xyz = jw[f_idx, n_idx].reshape(-1, 3)
    if result.joints_world_gt is not None:
        gt = np.asarray(result.joints_world_gt, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            re = root_errors(jw.astype(np.float64), gt)[f_idx, n_idx]
            je = joint_errors(jw.astype(np.float64), gt)[f_idx, n_idx].reshape(-1)
        root_error, joint_error = np.repeat(re, J).astype(np.float32), je.astype(np.float32)
    else:
        root_error = joint_error = np.full(rows * J, np.nan, np.float32)
    names = np.array([c.name for c in sorted(Invalid)], dtype=object)
    lookup = np.full(256, "UNKNOWN", dtype=object)
    lookup[[int(c) for c in sorted(Invalid)]] = names
    return {
        "sequence": np.full(rows * J, result.sequence, dtype=object),
        "frame": frame,
        "time": frame / float(result.fps),
        "track": track,
        "player": np.asarray(player_names(result), dtype=object)[track],
        "joint": np.asarray(BODY25_NAMES, dtype=object)[joint],
        "joint_index": joint,
        "x": xyz[:, 0].copy(), "y": xyz[:, 1].copy(), "z": xyz[:, 2].copy(),
        "valid": np.repeat(np.asarray(result.valid, bool)[f_idx, n_idx], J),
        "invalid_reason": lookup[np.repeat(code[f_idx, n_idx], J)],
        "root_error": root_error,
        "joint_error": joint_error,
    }


def to_dataframe(results: "Result | Iterable[Result]", include_absent: bool = False) -> "pd.DataFrame":
    """The tidy long table (see module docs) of one or several results as a pandas DataFrame."""
    pd = require("pandas", "the tidy-table export")
    results = [results] if hasattr(results, "joints_world") else list(results)
    frames = [pd.DataFrame(to_columns(r, include_absent)) for r in results]
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(COLUMNS))
    for col in ("sequence", "player", "joint", "invalid_reason"):
        df[col] = df[col].astype("category" if col in ("joint", "invalid_reason") else "string")
    return df


def write_table(results: "Result | Iterable[Result]", path: str | Path, format: str | None = None,
                include_absent: bool = False) -> Path:
    """Write the tidy table to ``.parquet`` (needs pyarrow) or ``.csv``, atomically.

    ``format`` is ``parquet`` or ``csv``; by default it follows the suffix.
    """
    path = Path(path)
    fmt = format or ("csv" if path.suffix.lower() == ".csv" else "parquet")
    if fmt not in ("parquet", "csv"):
        raise InputError(f"unknown table format '{fmt}'; expected parquet or csv", file=str(path))
    check_suffix(path, fmt)
    results = [results] if hasattr(results, "joints_world") else list(results)
    check_unique_sequences(results, fmt)
    if fmt == "parquet":
        require("pyarrow", "the Parquet export")
    df = to_dataframe(results, include_absent)
    with atomic_path(path) as tmp:
        if fmt == "parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False, na_rep="")
    return path
