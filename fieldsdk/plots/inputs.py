"""What a plot shows, from files: a result ``.npz`` (read by :func:`fieldsdk.io.outputs.read_result`)
and the clip it came from."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..result import Result


def attach_ground_truth(result: Result, sequence) -> Result:
    """``result`` with the ground truth (and player ids) of ``sequence``, checking they belong together."""
    T, N = sequence.observations.shape
    if tuple(result.valid.shape) != (T, N):
        raise InputError(f"result '{result.sequence}' has {result.valid.shape[0]} frames x "
                         f"{result.valid.shape[1]} tracks, sequence '{sequence.name}' {T} x {N}: they do "
                         "not belong together", field="sequence")
    return result.model_copy(update={"joints_world_gt": sequence.joints_world_gt,
                                     "player_ids": result.player_ids or sequence.player_ids})


def is_result_file(path: str | Path) -> bool:
    """True for a result ``.npz`` (by name and content), False for clips (video.json, FIFA dirs)."""
    path = Path(path)
    if not (path.is_file() and path.suffix.lower() == ".npz"):
        return False
    with np.load(path, allow_pickle=False) as z:
        return "joints_world" in z.files
