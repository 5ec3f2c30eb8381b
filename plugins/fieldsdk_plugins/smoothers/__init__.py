"""Built-in smoothers.

``none`` passes the refined root through unchanged; ``rts`` is a robust
Rauch–Tung–Striebel smoother with a constant-acceleration player model
(:mod:`fieldsdk.smoothing.rts`), run in the world frame along each track, after lifting
the flights a track shows (:mod:`fieldsdk.smoothing.flights`; ``flights=false`` turns that off).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from fieldsdk import Cameras, RootEstimate, Sequence, Smoother, SmootherStream, StageConfig, hookimpl
from fieldsdk.io.spill import Spill
from fieldsdk.smoothing.flights import FlightParams
from fieldsdk.smoothing.rts import RTSParams, smooth_world_roots
from fieldsdk.smoothing.rts_stream import RTSStream


class NoSmoothing(Smoother):
    """No smoothing: the refiner's root is the answer."""

    name = "none"
    context_frames = 0

    def smooth(self, sequence: Sequence, estimate: RootEstimate) -> RootEstimate:
        return estimate


_D = RTSParams()
_F = FlightParams()


class RTSConfig(StageConfig):
    q_horizontal: float = Field(_D.q_horizontal, gt=0, description="white-jerk density along the pitch, m^2/s^5")
    q_vertical: float = Field(_D.q_vertical, gt=0, description="white-jerk density of the root height, m^2/s^5")
    noise_scale: float = Field(_D.noise_scale, gt=0, description="multiplies each track's estimated measurement sd")
    max_gap_s: float = Field(0.25, ge=0, description="longest gap (seconds) still bridged; longer gaps split a track")
    huber_c: float = Field(_D.huber_c, gt=0, description="normalised innovation beyond which a frame is down-weighted")
    passes: int = Field(_D.passes, ge=1, le=5, description="1: forward gating only; 2+: refit with residual weights")
    flights: bool = Field(True, description="lift flights first: frames where the track bumps away from the camera "
                          "are moved back along their line of sight (fieldsdk.smoothing.flights)")
    flight_k_sigma: float = Field(_F.k_sigma, gt=0, description="flight threshold in robust noise units of the track")
    flight_min_excess_m: float = Field(_F.min_excess_m, ge=0, description="flight threshold floor, metres")
    flight_window_s: float = Field(_F.window_s, gt=0, description="half width (s) of the ground-distance baseline")
    flight_smooth_s: float = Field(_F.smooth_s, ge=0, description="half width (s) of the running mean of the excess")
    flight_min_duration_s: float = Field(_F.min_duration_s, ge=0, description="shortest flight (s)")


class RTSSmoother(Smoother):
    """Robust RTS smoother per track in the world frame (constant acceleration, noise per track), flights lifted first."""

    name = "rts"
    Config = RTSConfig

    def params(self, fps: float) -> RTSParams:
        c = self.config
        flights = FlightParams(k_sigma=c.flight_k_sigma, min_excess_m=c.flight_min_excess_m,
                               window_s=c.flight_window_s, smooth_s=c.flight_smooth_s,
                               min_duration_s=c.flight_min_duration_s) if c.flights else None
        return RTSParams(q_horizontal=c.q_horizontal, q_vertical=c.q_vertical, noise_scale=c.noise_scale,
                         max_gap=int(round(c.max_gap_s * fps)), huber_c=c.huber_c, passes=c.passes, flights=flights)

    def smooth(self, sequence: Sequence, estimate: RootEstimate) -> RootEstimate:
        cams = sequence.cameras
        valid = estimate.valid & np.isfinite(estimate.root_cam).all(-1)
        world = _to_world(estimate.root_cam, cams)
        sm = smooth_world_roots(world, valid, cams.centers, sequence.fps, self.params(sequence.fps))
        root = np.where(valid[..., None], _to_camera(sm, cams), estimate.root_cam)
        self.report_progress(sequence.num_frames, sequence.num_frames)
        return RootEstimate(root_cam=root, code=estimate.code, extras=dict(estimate.extras))

    def stream(self, frames: int, tracks: int, fps: float) -> "RTSSmootherStream":
        return RTSSmootherStream(frames, tracks, fps, self.params(fps))


def _to_world(root_cam: np.ndarray, cams: Cameras) -> np.ndarray:
    import torch                                   # loaded when a stage runs, not to list plugins

    from fieldsdk.core import geometry as geo

    return geo.camera_to_world(torch.from_numpy(np.ascontiguousarray(root_cam, dtype=np.float64)),
                               torch.from_numpy(cams.R), torch.from_numpy(cams.t)).numpy()


def _to_camera(world: np.ndarray, cams: Cameras) -> np.ndarray:
    import torch

    from fieldsdk.core import geometry as geo

    return geo.world_to_camera(torch.from_numpy(world), torch.from_numpy(cams.R), torch.from_numpy(cams.t)).numpy()


class RTSSmootherStream(SmootherStream):
    """The ``rts`` smoother streamed (:class:`fieldsdk.smoothing.rts_stream.RTSStream`), in camera axes."""

    def __init__(self, frames: int, tracks: int, fps: float, params: RTSParams) -> None:
        self.rts = RTSStream(frames, tracks, fps, params)
        self.code = Spill((frames, tracks), np.uint8)

    def observe(self, start: int, cameras: Cameras, estimate: RootEstimate) -> None:
        valid = estimate.valid & np.isfinite(estimate.root_cam).all(-1)
        self.rts.observe(start, _to_world(estimate.root_cam, cameras), valid, cameras.centers)
        self.code.write(start, estimate.code)

    def results(self, read, chunk: int):
        self.rts.prepare(chunk)
        for start, world in self.rts.results(chunk):
            seq = read(slice(start, start + len(world)))
            yield start, seq, RootEstimate(root_cam=_to_camera(world, seq.cameras),
                                           code=self.code.read(start, start + len(world)))

    def close(self) -> None:
        self.rts.close()
        self.code.close()


@hookimpl
def register_smoothers(register):
    register(NoSmoothing)
    register(RTSSmoother)
