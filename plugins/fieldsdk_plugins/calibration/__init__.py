"""Built-in calibration sources: thin adapters over :mod:`fieldsdk.calibration`.

* ``fifa-npz``: FIFA camera ``.npz`` files (a file, or a ``cameras/`` directory of ``{sequence}.npz``);
* ``soccernet-json``: SoccerNet (sn-calibration) camera JSON, converted to the pitch frame;
* ``homography``: pitch homographies (template plane -> image) decomposed into K, R, t.
  A JSON homography document may describe its own template (units, origin, ...), so
  ``fieldsdk run --calibration-source homography`` needs no options; config values set
  explicitly win over the file's.

File layouts: :mod:`fieldsdk.calibration.files`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError

from fieldsdk import CalibrationSource, Cameras, InputError, Sequence, StageConfig, hookimpl
from fieldsdk.calibration import PitchTemplate, cameras_from_soccernet
from fieldsdk.calibration.files import read_homography_file, read_soccernet_cameras, resolve_homography_file
from fieldsdk.calibration.homography_sequence import cameras_from_homographies
from fieldsdk.calibration.fifa import read_cameras


class FifaCameraSource(CalibrationSource):
    """FIFA camera .npz files: a file, or a cameras/ directory holding {sequence}.npz."""

    name = "fifa-npz"

    def read(self, path: Path, sequence: Sequence) -> Cameras:
        path = Path(path)
        if path.is_dir():
            path = path / f"{sequence.name}.npz"
        return read_cameras(path, frames=sequence.num_frames, image_size=sequence.cameras.image_size)


class SoccerNetCameraSource(CalibrationSource):
    """SoccerNet camera JSON (pan/tilt/roll, position_meters, z down) converted to the pitch frame."""

    name = "soccernet-json"

    class Config(StageConfig):
        unsupported_distortion: Literal["error", "drop"] = Field(
            "error", description="distortion fieldsdk cannot model (k3..k6, p1, p2, s1..s4): error, or drop (inexact)")
        tolerance: float = Field(0.0, description="largest |term| still taken as zero")
        source_image_size: tuple[int, int] | None = Field(
            None, description="(width, height) the parameters refer to (default twice the principal point)")

    def read(self, path: Path, sequence: Sequence) -> Cameras:
        cams, file = read_soccernet_cameras(path, sequence.name, sequence.num_frames)
        c = self.config
        return cameras_from_soccernet(cams, sequence.cameras.image_size,
                                      source_image_size=c.source_image_size,
                                      unsupported_distortion=c.unsupported_distortion,
                                      tolerance=c.tolerance, file=file)


class HomographyCameraSource(CalibrationSource):
    """Pitch homographies (template -> image) decomposed into K, R, t (square pixels, fixed principal point)."""

    name = "homography"

    class Config(StageConfig):
        units: Literal["metres", "yards"] = Field("metres", description="template units")
        origin: Literal["centre", "corner"] = Field(
            "centre", description="template origin: pitch centre or the corner at (0, 0)")
        y_axis: Literal["auto", "away", "toward"] = Field(
            "auto", description="template y relative to the main camera; auto: the one putting the camera "
                                "above the pitch")
        x_axis: Literal["right", "left"] = Field(
            "right", description="template x relative to the main camera: right (as fieldsdk's), left (a template "
                                 "measured from the other goal)")
        length: float | None = Field(None, description="pitch length in template units (default 105 m / 115 yd)")
        width: float | None = Field(None, description="pitch width in template units (default 68 m / 74 yd)")
        homography_image_size: tuple[int, int] | None = Field(
            None, description="(width, height) the homographies map into (default the sequence's)")
        principal_point: tuple[float, float] | None = Field(
            None, description="principal point in those pixels (default the image centre)")
        refine: bool = Field(True, description="fit f, R, t to the homography on the visible pitch")
        focal_tolerance: float = Field(0.02, description="relative focal agreement for a well-posed frame")
        require_well_posed: bool = Field(False, description="raise on ill-posed frames (default: warn)")

    report: dict[str, Any] | None = None

    def describe(self) -> dict[str, Any]:
        """Config, and the last read's diagnostics (they go into the result's metadata)."""
        out = super().describe()
        if self.report is not None:
            out["report"] = {**self.report, "ill_posed_frames": self.report["ill_posed_frames"][:100]}
        return out

    def read(self, path: Path, sequence: Sequence) -> Cameras:
        file = resolve_homography_file(path, sequence.name)
        Hs, settings = read_homography_file(file)
        c = self.config
        if settings:                      # the file describes itself; explicit config wins
            merged = {**settings, **c.model_dump(include=c.model_fields_set)}
            try:
                c = self.Config.model_validate({**c.model_dump(), **merged})
            except ValidationError as exc:
                e = exc.errors()[0]
                raise InputError(f"{e['msg']}", file=str(file), field=".".join(map(str, e["loc"]))) from None
        template = PitchTemplate(units=c.units, origin=c.origin, y_axis=c.y_axis, x_axis=c.x_axis, length=c.length,
                                 width=c.width)
        cams, self.report = cameras_from_homographies(
            Hs, sequence.num_frames, sequence.cameras.image_size, template=template,
            homography_image_size=c.homography_image_size, principal_point=c.principal_point, refine=c.refine,
            focal_tolerance=c.focal_tolerance, require_well_posed=c.require_well_posed, file=str(file),
            progress=self.report_progress)
        return cams


@hookimpl
def register_calibration_sources(register):
    register(FifaCameraSource)
    register(SoccerNetCameraSource)
    register(HomographyCameraSource)
