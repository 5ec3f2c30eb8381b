"""The refiners' per player-frame input features: the paper's groups, each switchable.

Groups, in this order (sizes for BODY_25):

===============  ====  ==========================================================
group            size  content
===============  ====  ==========================================================
``pose3d``         75  relative 3D pose, metres, camera axes, root-centred
``pose2d``        100  2D keypoints normalised by the image (u/W, v/H) (50) and by the
                       box ((u - cx)/w, (v - cy)/h) (50)
``box``             5  box descriptor [cx/W, cy/H, w/W, h/H, log(w/h)]
``camera``         12  [fx/W, fy/H, cx/W, cy/H, k1, k2, C (3), forward axis (3)]
``ground``          3  world hit of the lowest foot ray with the pitch plane (ray-ground)
``joint_mask``     25  1 where the joint is observed (2D and 3D), else 0
``pitch``         150  50 pitch landmarks (farthest-point sample of the pitch points,
                       chosen once per sequence) projected into the frame: 100
                       coordinates (u/W, v/H; 0 outside the image) + 50 in-image flags
===============  ====  ==========================================================

All groups: 370 (TCN, MLP); without ``joint_mask``: 345 (Transformer).

:func:`sequence_features` gives raw features with NaN where a value is missing;
:class:`FeatureStats` standardises with statistics from the training split and turns
every non-finite value into 0 (the training mean), so NaN/inf never reach a network.
"""

from __future__ import annotations

import itertools
from typing import Iterable, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict

from fieldsdk.core import geometry as geo
from fieldsdk.core.data import Sequence
from fieldsdk.initializers.ray_ground import ray_ground_sequence
from fieldsdk.refiners.keypoint_boxes import keypoint_boxes
from fieldsdk.core.joints import NUM_JOINTS
from fieldsdk.core.pitch import pitch_points

#: rows per float64 chunk when fitting and applying feature statistics (~115 MB at 220 columns)
STATS_CHUNK_ROWS = 65536

GROUPS: dict[str, int] = {
    "pose3d": 3 * NUM_JOINTS, "pose2d": 4 * NUM_JOINTS, "box": 5, "camera": 12, "ground": 3,
    "joint_mask": NUM_JOINTS, "pitch": 150,
}
NUM_LANDMARKS = 50


class FeatureConfig(BaseModel):
    """Which feature groups a refiner sees (all on: 370 inputs)."""

    model_config = ConfigDict(extra="forbid")

    pose3d: bool = True
    pose2d: bool = True
    box: bool = True
    camera: bool = True
    ground: bool = True
    joint_mask: bool = True
    pitch: bool = True
    #: the boxes the features are computed from: as given, or each clip's mapped to the training
    #: convention first (:mod:`fieldsdk.refiners.box_convention`; not a feature group)
    box_convention: Literal["as-given", "match"] = "as-given"
    #: where the box of the ``pose2d`` normalisation and the ``box`` group comes from: the detector's
    #: boxes, or the extent of the observed keypoints (:mod:`fieldsdk.refiners.keypoint_boxes`: no
    #: detector's box convention reaches the network; ``box_convention`` then has nothing to map)
    box_source: Literal["detector", "keypoints"] = "detector"

    @property
    def groups(self) -> list[str]:
        return [g for g in GROUPS if getattr(self, g)]

    @property
    def size(self) -> int:
        return sum(GROUPS[g] for g in self.groups)

    def slices(self) -> dict[str, slice]:
        """Column range of each enabled group in the feature vector."""
        out, i = {}, 0
        for g in self.groups:
            out[g] = slice(i, i + GROUPS[g])
            i += GROUPS[g]
        return out


# -- pitch landmarks -------------------------------------------------------------------
def default_pitch_points() -> np.ndarray:
    """``(P, 3)`` points on the standard markings (:func:`fieldsdk.core.pitch.pitch_points`)."""
    return np.asarray(pitch_points(), dtype=np.float64)


def farthest_point_sampling(points: np.ndarray, k: int = NUM_LANDMARKS) -> np.ndarray:
    """``k`` of ``points`` ``(P, 3)`` by greedy farthest-point sampling -> ``(k, 3)``.

    Deterministic: starts at the point nearest the pitch centre (ties: lowest index). With
    fewer than ``k`` points, the sample repeats the last point chosen.
    """
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[np.isfinite(pts).all(-1)]
    if len(pts) == 0:
        raise ValueError("farthest_point_sampling needs at least one finite point")
    chosen = [int(np.argmin(np.linalg.norm(pts, axis=1)))]
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    while len(chosen) < min(k, len(pts)):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pts - pts[i], axis=1))
    chosen += [chosen[-1]] * (k - len(chosen))
    return pts[chosen]


def pitch_landmarks(seq: Sequence, k: int = NUM_LANDMARKS) -> np.ndarray:
    """The sequence's ``k`` landmarks ``(k, 3)``: FPS of its pitch points (or the default model)."""
    pts = seq.pitch_points if seq.pitch_points is not None and len(seq.pitch_points) else default_pitch_points()
    return farthest_point_sampling(pts, k)


def project_landmarks(landmarks: torch.Tensor, K: torch.Tensor, R: torch.Tensor, t: torch.Tensor,
                      dist: torch.Tensor, image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Landmarks ``(L, 3)`` through per-frame cameras ``(T, ...)`` -> ``(T, L, 2)`` (u/W, v/H), ``(T, L)`` flags.

    A landmark counts as in the image when it is in front of the camera, its undistorted
    normalised coordinates lie within twice the image's half-extent (where the radial
    model is trustworthy) and its distorted pixel falls inside the image. Coordinates
    outside are 0.
    """
    W, H = image_size
    X = geo.world_to_camera(landmarks.expand(K.shape[0], -1, -1), R, t)          # (T, L, 3)
    z = X[..., 2]
    front = z > 1e-3
    Xs = torch.where(front[..., None], X, torch.ones_like(X))
    xy = Xs[..., :2] / Xs[..., 2:3]
    fx, fy = K[:, 0, 0, None], K[:, 1, 1, None]
    near = (xy[..., 0].abs() <= W / fx) & (xy[..., 1].abs() <= H / fy)
    uv = geo.project_camera(Xs, K, dist)
    inside = front & near & (uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0) & (uv[..., 1] < H)
    uvn = torch.stack((uv[..., 0] / W, uv[..., 1] / H), -1)
    return torch.where(inside[..., None], uvn, torch.zeros_like(uvn)), inside


# -- the features ----------------------------------------------------------------------
def sequence_features(seq: Sequence, config: FeatureConfig | None = None,
                      ground_cam: np.ndarray | None = None) -> np.ndarray:
    """Raw features ``(T, N, F)`` float32 of every player-frame, NaN where missing.

    Args:
        seq: the sequence.
        config: enabled groups (default: all, F = 370).
        ground_cam: ``(T, N, 3)`` the ray-ground hit in camera axes when the caller has it
            (``RootEstimate.extras['ground_cam']``); computed here otherwise.
    """
    cfg = config or FeatureConfig()
    o, c = seq.observations, seq.cameras
    T, N = o.shape
    W, H = c.image_size
    out: list[np.ndarray] = []
    kp = o.keypoints_2d
    jv = o.joint_valid
    kp_ok = np.where(jv[..., None], kp, np.nan)                                     # (T, N, 25, 2)
    b = keypoint_boxes(o) if cfg.box_source == "keypoints" else o.boxes
    bw, bh = b[..., 2] - b[..., 0], b[..., 3] - b[..., 1]
    bcx, bcy = (b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2
    with np.errstate(invalid="ignore", divide="ignore"):
        if cfg.pose3d:
            out.append(np.where(jv[..., None], o.pose_3d, np.nan).reshape(T, N, -1))
        if cfg.pose2d:
            img = kp_ok / np.array([W, H])
            boxn = np.stack(((kp_ok[..., 0] - bcx[..., None]) / np.where(bw > 0, bw, np.nan)[..., None],
                             (kp_ok[..., 1] - bcy[..., None]) / np.where(bh > 0, bh, np.nan)[..., None]), -1)
            out += [img.reshape(T, N, -1), boxn.reshape(T, N, -1)]
        if cfg.box:
            ratio = np.log(np.where((bw > 0) & (bh > 0), bw / np.where(bh > 0, bh, 1.0), np.nan))
            out.append(np.stack((bcx / W, bcy / H, bw / W, bh / H, ratio), -1))
        if cfg.camera:
            K = c.K
            cam = np.concatenate((np.stack((K[:, 0, 0] / W, K[:, 1, 1] / H, K[:, 0, 2] / W, K[:, 1, 2] / H), -1),
                                  c.dist, c.centers, c.forward), -1)                 # (T, 12)
            out.append(np.broadcast_to(cam[:, None], (T, N, 12)))
        if cfg.ground:
            if ground_cam is None:
                ground_cam = ray_ground_sequence(seq).extras["ground_cam"]
            gw = geo.camera_to_world(torch.from_numpy(np.asarray(ground_cam, dtype=np.float64)),
                                     torch.from_numpy(c.R), torch.from_numpy(c.t)).numpy()
            out.append(gw)
        if cfg.joint_mask:
            out.append(jv.astype(np.float64))
        if cfg.pitch:
            lm = torch.from_numpy(pitch_landmarks(seq))
            uv, inside = project_landmarks(lm, *(torch.from_numpy(a) for a in (c.K, c.R, c.t, c.dist)),
                                           image_size=(W, H))
            pf = torch.cat((uv.reshape(T, -1), inside.to(uv.dtype)), -1).numpy()     # (T, 150)
            out.append(np.broadcast_to(pf[:, None], (T, N, 150)))
    x = np.concatenate(out, -1).astype(np.float32) if out else np.zeros((T, N, 0), np.float32)
    x[~np.isfinite(x)] = np.nan
    return x


class FeatureStats(BaseModel):
    """Per-column mean and std of the training split's valid player-frames."""

    model_config = ConfigDict(extra="forbid")

    mean: list[float]
    std: list[float]
    clip: float = 10.0

    @classmethod
    def fit(cls, features: Iterable[np.ndarray], min_std: float = 1e-6) -> "FeatureStats":
        """Statistics over rows ``(M, F)`` (finite entries only, accumulated in float64).

        ``features`` is one array of rows or several (an iterable, read once). The sums run row after
        row from the running total, in float64 chunks of :data:`STATS_CHUNK_ROWS` rows, so memory stays
        a few chunks whatever ``M`` is, and splitting the rows over several arrays or chunks does not
        change the result (numpy reduces axis 0 row by row)."""
        it = iter(features)
        try:
            first = np.asarray(next(it))
        except StopIteration:
            raise ValueError("no feature rows to fit statistics on") from None
        F = first.shape[-1]
        s, s2, n = np.zeros(F), np.zeros(F), np.zeros(F)
        for x in itertools.chain([first], it):
            x = np.asarray(x).reshape(-1, F)
            for i in range(0, len(x), STATS_CHUNK_ROWS):
                c = np.asarray(x[i:i + STATS_CHUNK_ROWS], dtype=np.float64)
                ok = np.isfinite(c)
                c0 = np.where(ok, c, 0.0)
                s = np.concatenate([s[None], c0]).sum(0)
                s2 = np.concatenate([s2[None], c0 * c0]).sum(0)
                n += ok.sum(0)
        n = np.maximum(n, 1)
        mean = s / n
        std = np.sqrt(np.maximum(s2 / n - mean ** 2, 0.0))
        std = np.where(std < min_std, 1.0, std)
        return cls(mean=mean.tolist(), std=std.tolist())

    def apply(self, x: np.ndarray, *, inplace: bool = False) -> np.ndarray:
        """Standardise ``(*, F)``, clipped to ``±clip``; every non-finite entry becomes 0. float32 out.

        ``inplace=True`` overwrites ``x`` when it is a writable C-contiguous float32 array (the same
        numbers, chunk by chunk: no second copy of a training split's features), else copies."""
        mean = np.asarray(self.mean, dtype=np.float32)
        std = np.asarray(self.std, dtype=np.float32)
        if x.shape[-1] != len(mean):
            raise ValueError(f"features have {x.shape[-1]} columns, statistics {len(mean)}")
        own = (inplace and isinstance(x, np.ndarray) and x.dtype == np.float32 and x.flags.c_contiguous
               and x.flags.writeable)
        z = x if own else np.array(x, dtype=np.float32)
        rows = z.reshape(-1, z.shape[-1])
        for i in range(0, len(rows), STATS_CHUNK_ROWS):
            c = rows[i:i + STATS_CHUNK_ROWS]
            np.subtract(c, mean, out=c)
            np.divide(c, std, out=c)
            c[~np.isfinite(c)] = 0.0
            np.clip(c, -self.clip, self.clip, out=c)
        return z
