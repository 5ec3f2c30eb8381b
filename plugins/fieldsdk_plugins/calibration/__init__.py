"""Built-in calibration sources."""

from __future__ import annotations

from pathlib import Path

from fieldsdk import CalibrationSource, Cameras, Sequence, hookimpl
from fieldsdk.io import fifa

from .homography import HomographyCameraSource
from .soccernet import SoccerNetCameraSource


class FifaCameraSource(CalibrationSource):
    """FIFA camera .npz files: a file, or a cameras/ directory holding {sequence}.npz."""

    name = "fifa-npz"

    def read(self, path: Path, sequence: Sequence) -> Cameras:
        path = Path(path)
        if path.is_dir():
            path = path / f"{sequence.name}.npz"
        return fifa.read_cameras(path, frames=sequence.num_frames, image_size=sequence.cameras.image_size)


@hookimpl
def register_calibration_sources(register):
    register(FifaCameraSource)
    register(SoccerNetCameraSource)
    register(HomographyCameraSource)
