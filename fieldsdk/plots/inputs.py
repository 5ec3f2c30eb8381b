"""Loading what a plot shows from files: a result ``.npz`` and/or the clip it came from."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..result import Result

_META_KEYS = ("sequence", "fps", "player_ids", "summary")


def load_result(path: str | Path) -> Result:
    """A :class:`~fieldsdk.Result` from a result ``.npz`` written by ``fieldsdk run`` (no pickles).

    The ``.npz`` carries no ground truth; attach it with :func:`attach_ground_truth`.
    """
    from ..io.outputs import read_result_npz

    path = Path(path)
    if not path.is_file():
        raise InputError("no such result file", file=str(path))
    try:
        z = read_result_npz(path)
    except (OSError, ValueError) as exc:
        raise InputError(f"not a readable result .npz ({exc})", file=str(path)) from None
    missing = [k for k in ("joints_world", "root_cam", "root_init_cam", "valid", "invalid_reason") if k not in z]
    if missing:
        raise InputError(f"not a fieldsdk result: missing arrays {', '.join(missing)}", file=str(path))
    meta = z["metadata"]
    return Result(sequence=meta.get("sequence", path.stem), fps=float(meta.get("fps", 50.0)),
                  joints_world=z["joints_world"], root_cam=z["root_cam"], root_init_cam=z["root_init_cam"],
                  valid=z["valid"].astype(bool), invalid_reason=z["invalid_reason"].astype(np.uint8),
                  metadata={k: v for k, v in meta.items() if k not in _META_KEYS},
                  player_ids=meta.get("player_ids"))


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
