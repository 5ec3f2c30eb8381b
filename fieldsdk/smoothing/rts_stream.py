"""The ``rts`` smoother over a clip read in chunks: bounded memory, the whole-clip result to a tolerance.

:func:`~fieldsdk.smoothing.rts.smooth_world_roots` needs three things of a whole track: its
mean line of sight (the rotation), its measurement noise (a median of second differences)
and, per frame, the smoothed state, which depends on every later frame. Streamed:

1. :meth:`RTSStream.observe` sees the world roots chunk by chunk: it sums each track's line
   of sight and spills the roots and validity to disk (:class:`~fieldsdk.io.spill.Spill`);
2. :meth:`RTSStream.prepare` fixes the rotations, lifts the flights (``params.flights``,
   :mod:`fieldsdk.smoothing.flights`: whole tracks, written back into the spill) and
   estimates the noise from the spill, a group of tracks at a time (within
   :data:`NOISE_BUDGET_BYTES`);
3. :meth:`RTSStream.results` runs each pass's forward filter with its state carried from
   chunk to chunk, and a **fixed-lag** backward sweep: a frame is final once ``lag`` later
   frames have been filtered (at the clip's end, all are). Later passes consume the earlier
   pass's final frames (their residual weights), so the last pass lags ``passes x lag``.

The forward passes and statistics are those of the whole-clip smoother (equal to float
rounding); only the backward sweep's start is truncated. Its influence decays geometrically
with the lag: :data:`DEFAULT_LAG_S` keeps the difference to the whole-clip result far below
a millimetre (measured in ``tests/test_rts_stream.py`` and ``docs/performance.md``).
Memory: the chunk plus ``passes x lag`` frames of filter state, one noise (or flight) group, and
the camera centres (24 bytes a frame).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from fieldsdk.io.spill import Spill
from fieldsdk.smoothing.flights import lift_flights
from fieldsdk.smoothing.rts import (
    MIN_NOISE_SD, FilterModel, RTSParams, backward, forward, line_of_sight_rotation, noise_sd,
    residual_weights, segment_starts_after,
)

__all__ = ["DEFAULT_LAG_S", "NOISE_BUDGET_BYTES", "RTSStream"]

#: seconds of later frames the backward sweep sees before a frame is final
DEFAULT_LAG_S = 8.0
#: bytes of one group of tracks' whole-length series (and temporaries) while their noise is estimated
NOISE_BUDGET_BYTES = 32 * 2**20


class _LagPass:
    """One smoothing pass: forward state carried across blocks, fixed-lag backward sweep."""

    def __init__(self, model: FilterModel, lag: int) -> None:
        self.model, self.lag = model, lag
        self.x, self.P = model.initial_state()
        self.started = False
        self.buf: list[np.ndarray] | None = None            # xf, Pf, Pp, start of the frames not final yet

    def push(self, z, valid, start, r, final: bool = False) -> np.ndarray:
        """Filter a block; the smoothed positions ``(n, B)`` of the frames that became final."""
        if len(z):
            xf, Pf, Pp, self.x, self.P = forward(self.model, z, valid, start, r, self.x, self.P, self.started)
            self.started = True
            new = [xf, Pf, Pp, start]
            self.buf = new if self.buf is None else [np.concatenate((a, b)) for a, b in zip(self.buf, new)]
        if self.buf is None:
            return np.empty((0, len(self.model.groups)))
        n = len(self.buf[0]) if final else len(self.buf[0]) - self.lag
        if n <= 0:
            return np.empty((0, len(self.model.groups)))
        xs = backward(self.model, *self.buf)
        self.buf = [a[n:] for a in self.buf] if n < len(self.buf[0]) else None
        return xs[:n]


class RTSStream:
    """:func:`~fieldsdk.smoothing.rts.smooth_world_roots` of a clip of ``frames`` frames and
    ``tracks`` tracks, fed and read in chunks (see the module docstring for the three steps)."""

    def __init__(self, frames: int, tracks: int, fps: float, params: RTSParams = RTSParams(),
                 lag: int | None = None, directory: str | Path | None = None) -> None:
        self.frames, self.N, self.fps, self.params = frames, tracks, fps, params
        self.lag = int(round(DEFAULT_LAG_S * fps)) if lag is None else int(lag)
        self.sight = np.zeros((tracks, 2))
        self.world = Spill((frames, tracks, 3), np.float64, directory)
        self.valid = Spill((frames, tracks), np.bool_, directory)
        self.centers = Spill((frames, 3), np.float64, directory)
        self.Rz: np.ndarray | None = None

    def close(self) -> None:
        self.world.close()
        self.valid.close()
        self.centers.close()

    def observe(self, start: int, world: np.ndarray, valid: np.ndarray, centers: np.ndarray) -> None:
        """World roots ``(C, N, 3)``, validity ``(C, N)`` and camera centres ``(C, 3)`` of frames ``[start, start + C)``."""
        valid = valid & np.isfinite(world).all(-1)
        self.sight += np.where(valid[..., None], world - centers[:, None, :], 0.0)[..., :2].sum(0)
        self.world.write(start, np.where(valid[..., None], world, 0.0))
        self.valid.write(start, valid)
        self.centers.write(start, centers)

    def _local(self, a: int, b: int, cols: np.ndarray | slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Rotated roots ``(b - a, n, 3)`` (0 where invalid) and validity of frames ``[a, b)``."""
        w, v = self.world.read(a, b)[:, cols], self.valid.read(a, b)[:, cols]
        return np.where(v[..., None], np.einsum("nij,tnj->tni", self.Rz[cols], w), 0.0), v

    def prepare(self, chunk: int) -> None:
        """After every frame was observed: the rotations and each series' noise."""
        # the same rotation as line_of_sight_rotation on the whole track (its direction sum)
        sight = np.concatenate((self.sight, np.zeros((self.N, 1))), -1)[None]
        self.Rz = line_of_sight_rotation(sight, np.ones((1, self.N), bool), np.zeros((1, 3)))
        self.keep = np.zeros(self.N, bool)
        for a, b in _bounds(self.frames, chunk):
            self.keep |= self.valid.read(a, b).any(0)
        if self.params.flights is not None:
            self._lift_flights(chunk)
        sd = np.full(self.N * 3, MIN_NOISE_SD)
        # a group's whole-length series, its validity and noise_sd's temporaries (~4 copies)
        group = max(1, int(NOISE_BUDGET_BYTES // max(1, self.frames * 3 * (8 * 5 + 1))))
        for g in range(0, self.N, group):
            cols = np.arange(g, min(self.N, g + group))
            z = np.empty((self.frames, 3 * len(cols)))
            v = np.empty((self.frames, 3 * len(cols)), bool)
            for a, b in _bounds(self.frames, chunk):
                za, va = self._local(a, b, cols)
                z[a:b], v[a:b] = za.reshape(b - a, -1), np.repeat(va, 3, axis=1)
            sd[3 * cols[0]:3 * cols[-1] + 3] = noise_sd(z, v)
            del z, v
        self.r = (sd * self.params.noise_scale) ** 2                       # (3N,) measurement variance

    def _lift_flights(self, chunk: int) -> None:
        """:func:`~fieldsdk.smoothing.flights.lift_flights` on the spilled roots, a group of whole tracks
        at a time (within :data:`NOISE_BUDGET_BYTES`), written back in place."""
        centers = np.concatenate([self.centers.read(a, b) for a, b in _bounds(self.frames, chunk)])
        # a track's roots, distance, baseline sums and the detector's running windows (~40 doubles a frame)
        group = max(1, int(NOISE_BUDGET_BYTES // max(1, self.frames * 8 * 40)))
        for g in range(0, self.N, group):
            cols = np.arange(g, min(self.N, g + group))
            parts = [(self.world.read(a, b)[:, cols], self.valid.read(a, b)[:, cols])
                     for a, b in _bounds(self.frames, chunk)]
            world = np.concatenate([w for w, _ in parts])
            valid = np.concatenate([v for _, v in parts])
            del parts
            lifted, flight = lift_flights(world, valid, centers, self.fps, self.params.flights)
            if not flight.any():
                continue
            for a, b in _bounds(self.frames, chunk):
                if flight[a:b].any():
                    block = self.world.read(a, b)
                    block[:, cols] = np.where(valid[a:b, :, None], lifted[a:b], 0.0)
                    self.world.write(a, block)

    def results(self, chunk: int) -> Iterator[tuple[int, np.ndarray]]:
        """``(start, smoothed world roots (n, N, 3))`` in frame order, NaN where invalid."""
        p = self.params
        n = self.N
        q = np.tile([p.q_horizontal, p.q_horizontal, p.q_vertical], n).astype(float)
        model = FilterModel.of(q, np.repeat(np.arange(n), 3), 1.0 / self.fps, p.huber_c)
        passes = [_LagPass(model, self.lag) for _ in range(p.passes)]
        # inputs of the frames some pass has not finished: z, valid, start (each (k, 3N))
        pending: list[np.ndarray] | None = None
        fed = [0] * p.passes                   # frames each pass has been given
        out = 0                                # frames yielded
        last = None
        bounds = _bounds(self.frames, chunk)
        for i, (a, b) in enumerate(bounds):
            z, v = self._local(a, b)
            zb, vb = z.reshape(b - a, 3 * n), np.repeat(v, 3, axis=1)
            starts, last = segment_starts_after(vb, p.max_gap, last)
            blk = [zb, vb, starts]
            pending = blk if pending is None else [np.concatenate((x, y)) for x, y in zip(pending, blk)]
            final = i == len(bounds) - 1
            xs = None
            for k, lp in enumerate(passes):
                lo = fed[k] - out
                if k == 0:
                    zk, vk, sk = (x[lo:] for x in pending)
                    rk = np.broadcast_to(self.r, zk.shape)
                else:
                    zk, vk, sk = (x[lo:lo + len(xs)] for x in pending)
                    w = residual_weights(zk, vk, xs, self.r, p.huber_c)
                    rk = self.r / np.repeat(w, 3, axis=1)
                fed[k] += len(zk)
                xs = lp.push(zk, vk, sk, rk, final)
            done = len(xs)
            if done:
                vd = pending[1][:done].reshape(done, n, 3)[..., 0]
                local = np.where(vd[..., None], xs.reshape(done, n, 3), np.nan)
                local[:, ~self.keep] = np.nan
                yield out, np.einsum("nji,tnj->tni", self.Rz, local)
                pending = [x[done:] for x in pending]
                out += done


def _bounds(frames: int, chunk: int) -> list[tuple[int, int]]:
    return [(s, min(s + chunk, frames)) for s in range(0, frames, chunk)]
