"""A learned refiner in use: network + feature statistics + target statistics + windowing.

:class:`RefinerModel` turns a sequence and its initial root into a refined root:
features -> standardise -> 41/8 windows per track -> network -> overlap-averaged per
frame -> de-normalise -> ``root = init + Δroot`` (``residual`` mode) or ``root`` itself
(``direct`` mode, the paper's ablation baseline). Inference is deterministic (eval mode,
no sampling, fixed window order) and batched: every window of every track of a chunk is
gathered from one flat feature tensor into large batches, under ``torch.inference_mode``.
Faster windowings (``stride``, ``full``) trade the paper's overlap for fewer FLOPs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator
from torch import nn

from fieldsdk.core.data import Sequence
from fieldsdk.core.mirror import MIRROR_JOINTS, mirror_points, mirror_sequence
from fieldsdk.initializers.ray_ground import ray_ground_sequence
from fieldsdk.refiners.features import FeatureConfig, FeatureStats, sequence_features
from fieldsdk.refiners.nets import build_net, count_parameters
from fieldsdk.stages import RootEstimate
from fieldsdk.core.validity import Invalid, combine
from fieldsdk.refiners.windows import STRIDE, WINDOW, Windows, span_windows, track_spans

Mode = Literal["residual", "direct"]
#: ``exact``: the paper's 41/8 windows; ``stride``: 41-frame windows without overlap
#: (each frame seen about once); ``full``: one row per track over its whole span (TCN, MLP)
Windowing = Literal["exact", "stride", "full"]
#: window positions per forward pass (bounded activation memory, large matmuls)
POSITIONS_PER_BATCH = 16384


def mirror_root_estimate(init: RootEstimate) -> RootEstimate:
    """``init`` of the mirror image (:mod:`fieldsdk.core.mirror`): camera-axes points ``x -> -x``
    (the root and ``ground_cam``), the foot joint left/right swapped, other extras as they are."""
    extras = dict(init.extras)
    if "ground_cam" in extras:
        extras["ground_cam"] = mirror_points(extras["ground_cam"])
    if "foot_joint" in extras:
        extras["foot_joint"] = MIRROR_JOINTS[np.asarray(extras["foot_joint"])]
    return RootEstimate(mirror_points(init.root_cam), init.code, extras)


class TargetStats(BaseModel):
    """Per-axis mean and std (metres, camera axes) of the regression target on the training split."""

    model_config = ConfigDict(extra="forbid")

    mean: list[float]
    std: list[float]


class ModelSpec(BaseModel):
    """Everything but the tensors that a trained refiner needs (stored in the weights' metadata)."""

    model_config = ConfigDict(extra="forbid")

    arch: str
    net: dict[str, Any] = {}
    mode: Mode = "residual"
    initializer: str = "ray-ground"
    #: the initializer's config the residual was trained on (empty: its defaults)
    initializer_config: dict[str, Any] = {}
    window: int = Field(WINDOW, ge=1, description="frames per window")
    stride: int = Field(STRIDE, ge=1, description="frames between the starts of two windows")
    features: FeatureConfig = FeatureConfig()
    feature_stats: FeatureStats
    target_stats: TargetStats

    @model_validator(mode="after")
    def _stride_fits_the_window(self) -> "ModelSpec":
        if self.stride > self.window:      # frames between two windows would get no answer
            raise ValueError(f"stride {self.stride} is more than the window of {self.window} frames; "
                             "expected 1 <= stride <= window")
        return self


@dataclass
class RefinerModel:
    spec: ModelSpec
    net: nn.Module
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def create(cls, spec: ModelSpec) -> "RefinerModel":
        net = build_net(spec.arch, in_features=spec.features.size, **spec.net)
        return cls(spec, net)

    # -- the pieces ---------------------------------------------------------------------
    def features(self, seq: Sequence, init: RootEstimate) -> np.ndarray:
        """Standardised features ``(T, N, F)`` float32 (finite everywhere)."""
        raw = sequence_features(seq, self.spec.features, init.extras.get("ground_cam"))
        return self.spec.feature_stats.apply(raw)

    def windows(self, valid: np.ndarray, windowing: Windowing = "exact", spans: np.ndarray | None = None,
                offset: int = 0) -> tuple[Windows, np.ndarray | None]:
        """The windows ``windowing`` runs over ``valid`` ``(T, N)`` and, for ``full``, their extents.

        ``spans`` ``(N, 2)`` are the tracks' absolute first/one-past-last valid frames over the
        whole clip when ``valid`` is a chunk starting at frame ``offset`` (streaming); the
        chunk then gets exactly the whole clip's windows that lie inside it.
        """
        T = valid.shape[0]
        local = track_spans(valid)
        if spans is None:
            spans = local + offset
        size, stride = self.spec.window, self.spec.stride
        if windowing == "stride":
            stride = size
        if windowing != "full":
            return span_windows(spans, size, stride, offset, (offset, offset + T)), None
        if self.spec.arch == "transformer":
            raise ValueError("windowing 'full' needs a convolutional or frame-wise refiner (tcn, mlp); "
                             "the transformer's learned positions cover one 41-frame window: use 'stride'")
        # one row per track over its span (the whole clip's, cut to this chunk: a row must not
        # start or end at a gap that the whole-clip row runs through); shorter than a window:
        # edge padded as in 'exact'
        a, b = np.clip(spans[:, 0] - offset, 0, T), np.clip(spans[:, 1] - offset, 0, T)
        has = b > a
        a, b, player = a[has], b[has], np.flatnonzero(has)
        ext = np.maximum(b - a, size)
        L = int(ext.max()) if len(ext) else size
        raw = a[:, None] + np.arange(L)
        fr = np.clip(raw, a[:, None], b[:, None] - 1)
        extent = np.arange(L) < ext[:, None]
        return Windows(fr, player.astype(np.int64), (raw == fr) & extent), extent

    def predict_windows(self, x: torch.Tensor, mask: torch.Tensor, batch_size: int = 256,
                        extent: torch.Tensor | None = None) -> torch.Tensor:
        """Network output ``(W, L, 3)`` (normalised) for window features ``(W, L, F)``, masks ``(W, L)``."""
        self.net.eval()
        with torch.inference_mode():
            outs = [self.net(x[i:i + batch_size], mask[i:i + batch_size],
                             None if extent is None else extent[i:i + batch_size])
                    for i in range(0, len(x), batch_size)]
            return torch.cat(outs) if outs else torch.zeros((0, x.shape[1], 3))

    def denormalise(self, y: np.ndarray) -> np.ndarray:
        ts = self.spec.target_stats
        return y * np.asarray(ts.std) + np.asarray(ts.mean)

    @property
    def frame_wise(self) -> bool:
        """True for a network whose output frame sees only its own input frame (the MLP): every
        windowing then gives the same answer, and it runs once per valid player-frame."""
        return bool(getattr(self.net, "frame_wise", False))

    # -- the whole step -----------------------------------------------------------------
    def refine(self, seq: Sequence, init: RootEstimate, batch_size: int | None = None,
               windowing: Windowing = "exact", device: str | torch.device = "cpu",
               bf16: bool = False, positions_per_batch: int = POSITIONS_PER_BATCH,
               progress: Callable[[int, int], None] | None = None, mirror: bool = False) -> RootEstimate:
        """Refined root of every valid player-frame of ``seq`` (invalid stays NaN with its code).

        All windows of all players are gathered into batches of about ``positions_per_batch``
        window positions (or ``batch_size`` windows when given) straight from one flat
        feature tensor; predictions are overlap-averaged with one scatter-add per batch.
        ``init.extras`` may carry ``frame_offset`` and ``track_spans`` (streaming, see
        :meth:`windows`). ``progress(done, total)`` is called after each batch, with the share
        of windows done expressed in frames of the sequence (``T * done_windows // windows``).

        ``mirror``: mirror test-time augmentation — the network also runs on the clip's mirror
        image (:mod:`fieldsdk.core.mirror`, with the initial root mirrored, not recomputed)
        and its answer, mirrored back, is averaged with the direct one: twice the network's
        work, the same windows, so streaming still equals the whole-clip run.
        """
        T, N = init.code.shape
        valid = init.valid
        if mirror and self.spec.features.ground and "ground_cam" not in init.extras:
            # the mirror pass must see the mirror of this clip's ground hits (what the direct pass
            # computes), not hits recomputed on the mirror image: where two feet tie for lowest,
            # ray-ground picks the first, which differs between the two (an initializer other
            # than ray-ground passes no hits)
            init = RootEstimate(init.root_cam, init.code,
                                dict(init.extras, ground_cam=ray_ground_sequence(seq).extras["ground_cam"]))
        if not mirror:
            out = self._network_output(seq, init, batch_size, windowing, device, bf16, positions_per_batch, progress)
        else:
            halves = [None, None] if progress is None else [
                lambda d, t: progress(d // 2, t), lambda d, t: progress((t + d) // 2, t)]
            out = self._network_output(seq, init, batch_size, windowing, device, bf16, positions_per_batch,
                                       halves[0])
            back = self._network_output(mirror_sequence(seq), mirror_root_estimate(init), batch_size, windowing,
                                        device, bf16, positions_per_batch, halves[1])
            out = 0.5 * (out + mirror_points(back))
        root = init.root_cam + out if self.spec.mode == "residual" else out
        ok = valid & np.isfinite(root).all(-1)
        code = combine(init.code, np.where(ok | ~valid, 0, int(Invalid.REFINER)).astype(np.uint8))
        root = np.where((code == 0)[..., None], root, np.nan)
        return RootEstimate(root, code, dict(init.extras))

    def _network_output(self, seq: Sequence, init: RootEstimate, batch_size: int | None, windowing: Windowing,
                        device: str | torch.device, bf16: bool, positions_per_batch: int,
                        progress: Callable[[int, int], None] | None) -> np.ndarray:
        """The de-normalised, overlap-averaged network output ``(T, N, 3)`` (NaN where no window saw a frame)."""
        if self.frame_wise:
            step = batch_size * self.spec.window if batch_size else positions_per_batch
            return self._frame_wise_output(seq, init, device, bf16, step, progress)
        T, N = init.code.shape
        valid = init.valid
        dev = torch.device(device)
        win, extent = self.windows(valid, windowing, init.extras.get("track_spans"),
                                   int(init.extras.get("frame_offset", 0)))
        out = np.full((T, N, 3), np.nan)
        if len(win):
            x = torch.from_numpy(self.features(seq, init)).reshape(T * N, -1).to(dev)
            vflat = torch.from_numpy(valid.reshape(-1)).to(dev)
            flat = torch.from_numpy(win.frames * N + win.player[:, None]).to(dev)       # (W, L)
            contrib = torch.from_numpy(win.unique).to(dev)
            ext = None if extent is None else torch.from_numpy(extent).to(dev)
            L = flat.shape[1]
            step = batch_size or max(1, positions_per_batch // L)
            acc = torch.zeros(T * N, 3, dtype=torch.float64, device=dev)
            cnt = torch.zeros(T * N, dtype=torch.float64, device=dev)
            self.net.eval()
            with torch.inference_mode(), torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
                for i in range(0, len(flat), step):
                    f = flat[i:i + step]
                    m = vflat[f]
                    e = None if ext is None else ext[i:i + step]
                    if e is not None:
                        m = m & e
                    y = self.net(x[f], m, e).double().reshape(-1, 3)
                    keep = (m & contrib[i:i + step]).reshape(-1)
                    idx = f.reshape(-1)[keep]
                    acc.index_add_(0, idx, y[keep])
                    cnt.index_add_(0, idx, torch.ones_like(idx, dtype=torch.float64))
                    if progress is not None:
                        progress(T * min(i + step, len(flat)) // len(flat), T)
            mean = (acc / cnt[:, None]).cpu().numpy().reshape(T, N, 3)
            mean[(cnt == 0).cpu().numpy().reshape(T, N)] = np.nan
            out = self.denormalise(mean)
        return out

    def _frame_wise_output(self, seq: Sequence, init: RootEstimate, device: str | torch.device, bf16: bool,
                           positions_per_batch: int, progress: Callable[[int, int], None] | None) -> np.ndarray:
        """:meth:`_network_output` of a frame-wise network: each valid player-frame once, in batches of
        ``positions_per_batch`` (the windowed path's answer, which averages identical copies)."""
        T, N = init.code.shape
        out = np.full((T * N, 3), np.nan)
        idx = np.flatnonzero(init.valid.reshape(-1))
        if len(idx):
            dev = torch.device(device)
            x = torch.from_numpy(self.features(seq, init).reshape(T * N, -1)[idx]).to(dev)
            ys = []
            self.net.eval()
            with torch.inference_mode(), torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
                for i in range(0, len(x), positions_per_batch):
                    xi = x[i:i + positions_per_batch][None]
                    ys.append(self.net(xi, torch.ones(xi.shape[:2], dtype=torch.bool, device=dev))[0].double())
                    if progress is not None:
                        progress(T * min(i + positions_per_batch, len(x)) // len(x), T)
            out[idx] = self.denormalise(torch.cat(ys).cpu().numpy())
        return out.reshape(T, N, 3)

    def context_frames(self, windowing: Windowing = "exact") -> int:
        """Frames of context a chunk needs on each side for its inner frames to match a whole-clip run."""
        if self.frame_wise:
            return 0
        if windowing == "full":
            return int(getattr(self.net, "receptive_half_width", 0))
        return self.spec.window

    def num_parameters(self) -> int:
        return count_parameters(self.net)
