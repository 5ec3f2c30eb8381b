"""Anchoring: the relative skeleton placed at the refined root and moved to the pitch frame, with
the reason each player-frame has no answer (the paper's third step)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.core.validity import Invalid, combine
from fieldsdk.result import Result
from fieldsdk.stages import RootEstimate

__all__ = ["MAX_RESIDUAL_M", "ROOT_HEIGHT_RANGE_M", "answer_codes", "assemble_result", "fallback_of"]


#: a refined root farther than this (metres) from the initial one is no answer (``REFINER``): learned
#: residuals are decimetres, the direct-regression variants' errors a few metres
MAX_RESIDUAL_M = 10.0
#: the root's plausible pitch height (metres): from lying on the pitch (with upstream errors) to the
#: highest header; outside it the player-frame is ``IMPLAUSIBLE``
ROOT_HEIGHT_RANGE_M = (-1.0, 5.0)


def answer_codes(seq: Sequence, init: RootEstimate, refined: RootEstimate) -> np.ndarray:
    """``(T, N)`` uint8: why a player-frame has no answer, first reason first — the observation's,
    the initializer's, the refiner's (``REFINER``: non-finite, or more than :data:`MAX_RESIDUAL_M`
    from the initial root), then ``IMPLAUSIBLE`` (a root outside :data:`ROOT_HEIGHT_RANGE_M`)."""
    c = seq.cameras
    root = np.asarray(refined.root_cam, np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.isfinite(root).all(-1)
        step = np.linalg.norm(root - init.root_cam, axis=-1)
        far = finite & (init.code == 0) & ~(step <= MAX_RESIDUAL_M)
        height = np.einsum("ti,tni->tn", c.R[:, :, 2], root - c.t[:, None, :])      # pitch z of the root
        lo, hi = ROOT_HEIGHT_RANGE_M
        odd = finite & ~((height >= lo) & (height <= hi))
    refiner = np.where(~finite | far, int(Invalid.REFINER), 0).astype(np.uint8)
    o = seq.observations
    absent = np.where(o.present, np.uint8(0), np.uint8(Invalid.ABSENT))     # whatever a stage says
    return combine(o.invalid if o.invalid is not None else absent, absent, init.code, refined.code, refiner,
                   np.where(odd, int(Invalid.IMPLAUSIBLE), 0).astype(np.uint8))


def assemble_result(seq: Sequence, init: RootEstimate, refined: RootEstimate,
                    metadata: dict[str, Any]) -> Result:
    """Anchor the relative skeleton at the refined root and move it to the pitch frame."""
    o, c = seq.observations, seq.cameras
    code = answer_codes(seq, init, refined)
    valid = code == 0
    joints_cam = np.where(valid[..., None], refined.root_cam, 0.0)[:, :, None, :] + o.pose_3d   # (T, N, 25, 3)
    T, N = valid.shape
    jw = geo.camera_to_world(torch.from_numpy(joints_cam.reshape(T, N * 25, 3)),
                             torch.from_numpy(c.R), torch.from_numpy(c.t)).numpy().reshape(T, N, 25, 3)
    jw = np.where(valid[..., None, None], jw, np.nan)
    nan3 = np.full((T, N, 3), np.nan)
    return Result(
        sequence=seq.name, fps=seq.fps, joints_world=jw.astype(np.float32),
        root_cam=np.where(valid[..., None], refined.root_cam, nan3),
        root_init_cam=np.where((init.code == 0)[..., None], init.root_cam, nan3),
        valid=valid, invalid_reason=code, metadata=metadata, player_ids=seq.player_ids,
        joints_world_gt=seq.joints_world_gt, init_fallback=fallback_of(init, valid))


def fallback_of(init: RootEstimate, valid: np.ndarray) -> np.ndarray | None:
    """``(T, N)`` bool: the valid player-frames the initializer answered with its fallback
    (``extras['fallback']``, e.g. skeleton-fit's ray-ground roots), None without one."""
    fb = init.extras.get("fallback")
    return None if fb is None else np.asarray(fb, bool) & valid
