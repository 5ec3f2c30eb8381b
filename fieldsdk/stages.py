"""Base classes of the four stage kinds a plugin can provide.

A plugin class names itself (``name``), documents itself (``description``), and declares a
pydantic ``Config`` (extra fields forbidden) that the :class:`~fieldsdk.Pipeline` validates
before anything runs. Stages hold no global state: one instance per configuration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from .data import Cameras, Sequence


class StageConfig(BaseModel):
    """Base of every plugin's config: unknown fields are an error."""

    model_config = ConfigDict(extra="forbid")


class Stage:
    kind: ClassVar[str] = ""
    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    Config: ClassVar[type[StageConfig]] = StageConfig

    def __init__(self, config: StageConfig | dict[str, Any] | None = None) -> None:
        if isinstance(config, self.Config):
            self.config = config
        else:
            self.config = self.Config.model_validate(dict(config or {}))

    def describe(self) -> dict[str, Any]:
        """What goes into a result's metadata about this stage."""
        return {"name": self.name, "config": self.config.model_dump(mode="json")}


@dataclass
class RootEstimate:
    """Per player-frame root positions in camera axes.

    Attributes:
        root_cam: ``(T, N, 3)`` metres, NaN where invalid.
        code: ``(T, N)`` uint8 :class:`~fieldsdk.validity.Invalid` codes (0 = valid).
        extras: stage-specific arrays (e.g. the ground hit ``ground_cam`` ``(T, N, 3)``).
    """

    root_cam: np.ndarray
    code: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def valid(self) -> np.ndarray:
        return self.code == 0


class PoseSource(Stage):
    """Reads player observations (and cameras, where the format carries them) from a path."""

    kind: ClassVar[str] = "pose-source"

    def can_read(self, path: Path) -> bool:
        """True when this source recognises ``path`` (used by ``pose_source="auto"``)."""
        raise NotImplementedError

    def sequence_names(self, path: Path) -> list[str]:
        """Names of the sequences at ``path`` (a single-clip file has one)."""
        raise NotImplementedError

    def read(self, path: Path, sequence: str | None = None) -> Sequence:
        """Load one sequence (the only one when ``sequence`` is None)."""
        raise NotImplementedError


class CalibrationSource(Stage):
    """Produces per-frame cameras for a sequence from a calibration file or directory."""

    kind: ClassVar[str] = "calibration-source"

    def read(self, path: Path, sequence: Sequence) -> Cameras:
        """Cameras for ``sequence`` (``T`` frames, its image size) from ``path``."""
        raise NotImplementedError


class Initializer(Stage):
    """Geometric root initialisation: observations + cameras -> root in camera axes."""

    kind: ClassVar[str] = "initializer"

    def initialize(self, sequence: Sequence) -> RootEstimate:
        raise NotImplementedError


class Refiner(Stage):
    """Refines (or replaces) the initial root; sees the whole sequence for temporal context."""

    kind: ClassVar[str] = "refiner"

    def refine(self, sequence: Sequence, init: RootEstimate) -> RootEstimate:
        raise NotImplementedError


STAGE_BASES: dict[str, type[Stage]] = {
    c.kind: c for c in (PoseSource, CalibrationSource, Initializer, Refiner)
}
