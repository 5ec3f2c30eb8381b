"""Built-in pose sources: ``video-json`` files and ``fifa`` directories."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field

from fieldsdk import OpenedInput, PoseSource, Sequence, StageConfig, hookimpl
from fieldsdk.core.errors import InputError
from fieldsdk.io import fifa, videojson


class VideoJsonSource(PoseSource):
    """fieldsdk's own single-clip video.json document (.json, or gzip-compressed .json.gz)."""

    name = "video-json"

    def can_read(self, path: Path) -> bool:
        return videojson.is_video_json(path)

    def sequence_names(self, path: Path) -> list[str]:
        return [videojson.read_name(path)]

    def read(self, path: Path, sequence: str | None = None) -> Sequence:
        path = Path(path)
        if not path.is_file():
            raise InputError("no such file", file=str(path))
        seq = videojson.read_video_json(path)
        if sequence is not None and sequence != seq.name:
            raise InputError(f"holds sequence '{seq.name}', not '{sequence}'", file=str(path))
        return seq

    def open(self, path: Path) -> OpenedInput:
        """One clip per document: its name from the document's head, its data parsed once, when first read."""
        name = videojson.read_name(path)
        parsed: list[Sequence] = []

        def reader(want: str) -> Sequence:
            if want != name:
                raise InputError(f"holds sequence '{name}', not '{want}'", file=str(path))
            if not parsed:
                parsed.append(self.read(path, name))
            return parsed[0]

        return OpenedInput(self, Path(path), [name], reader)


class FifaConfig(StageConfig):
    fps: float | None = Field(None, gt=0, description=(
        "frames per second; default: the directory's fps.json (fieldsdk writes it), else 50 (the FIFA release)"))
    image_size: tuple[Annotated[int, Field(gt=0)], Annotated[int, Field(gt=0)]] | None = Field(None, description=(
        "(width, height) of the frames; default 1920 x 1080 (the FIFA release; the layout records none)"))


class FifaSource(PoseSource):
    """A FIFA Skeletal Tracking Light directory (cameras/, boxes/, skel_2d/, skel_3d/, ...)."""

    name = "fifa"
    Config = FifaConfig

    def can_read(self, path: Path) -> bool:
        return fifa.is_fifa_dir(path)

    def sequence_names(self, path: Path) -> list[str]:
        return fifa.sequence_names(path)

    def listed_names(self, path: Path) -> list[str]:
        return fifa.sequence_names(path, check_files=False)

    def read(self, path: Path, sequence: str | None = None) -> Sequence:
        if sequence is None:
            names = fifa.sequence_names(path)
            if len(names) != 1:
                raise InputError(f"holds {len(names)} sequences; name one ({', '.join(names)})",
                                 file=str(path))
            sequence = names[0]
        return fifa.read_sequence(path, sequence, fps=self.config.fps, image_size=self.config.image_size)

    # -- streaming (fieldsdk.streaming): the arrays are memory-mapped, a chunk reads its frames only
    def num_frames(self, path: Path, sequence: str) -> int:
        return fifa.sequence_frames(path, sequence)

    def read_frames(self, path: Path, sequence: str, frames: slice) -> Sequence:
        return fifa.read_sequence(path, sequence, fps=self.config.fps, frames=frames,
                                  image_size=self.config.image_size)


@hookimpl
def register_pose_sources(register):
    register(VideoJsonSource)
    register(FifaSource)
