"""Base classes of the stage kinds a plugin can provide, and the one table of those kinds.

A plugin class names itself (``name``), documents itself (``description``), and declares a
pydantic ``Config`` (extra fields forbidden) that the :class:`~fieldsdk.Pipeline` validates
before anything runs. Stages hold no global state: one instance per configuration.
"""

from __future__ import annotations

import difflib
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from fieldsdk.core.data import Cameras, Sequence
from fieldsdk.core.errors import PluginError, setting_location


#: ``progress(done, total)``: how far a slow stage is through the sequence, in frames
ProgressCallback = Callable[[int, int], None]


class StageConfig(BaseModel):
    """Base of every plugin's config: unknown fields are an error, and so is a NaN or infinite number."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    def effective(self) -> dict[str, Any]:
        """The settings that change what the stage computes (all of them unless a config says
        otherwise, e.g. a parameter only one mode reads); a refiner trained after a stage with
        other effective settings warns (:class:`~fieldsdk.InitializerMismatchWarning`)."""
        return self.model_dump()


def follow_trained_settings(initializer: str, given: dict[str, Any], trained_initializer: str | None,
                            recorded: dict[str, Any] | None) -> dict[str, Any]:
    """The config to build ``initializer`` with before a refiner trained after ``trained_initializer``
    with ``recorded`` settings: the recorded settings where ``given`` leaves them unset (the same
    initializer only), the given ones winning."""
    if trained_initializer != initializer or not recorded:
        return dict(given)
    return {**recorded, **given}


#: each thread's progress callbacks, by stage object (see :attr:`Stage.progress`)
_progress = threading.local()


class Stage:
    kind: ClassVar[str] = ""
    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    Config: ClassVar[type[StageConfig]] = StageConfig

    @property
    def progress(self) -> ProgressCallback | None:
        """Set by the :class:`~fieldsdk.Pipeline` while it runs (``run_all(..., progress=...)``;
        the CLI passes a progress bar): ``progress(done, total)`` in frames. Per thread: threads
        sharing a pipeline each report to their own callback."""
        return getattr(_progress, "by_stage", {}).get(id(self))

    @progress.setter
    def progress(self, value: ProgressCallback | None) -> None:
        by_stage = _progress.__dict__.setdefault("by_stage", {})
        if value is None:
            by_stage.pop(id(self), None)
        else:
            by_stage[id(self)] = value

    def report_progress(self, done: int, total: int) -> None:
        """A slow stage calls this as it goes (e.g. per chunk of frames); a no-op by default."""
        if self.progress is not None:
            self.progress(int(done), int(total))

    def __init__(self, config: StageConfig | dict[str, Any] | None = None) -> None:
        if isinstance(config, self.Config):
            self.config = config
            return
        if config is not None and not isinstance(config, (dict, BaseModel)):
            raise PluginError(f"{self.kind} '{self.name}' config must be a mapping, got "
                              f"{type(config).__name__}")
        if isinstance(config, BaseModel):
            config = config.model_dump()
        try:
            self.config = self.Config.model_validate(dict(config or {}))
        except ValidationError as exc:
            raise config_error(self.kind, self.name, self.Config, exc) from None

    def describe(self) -> dict[str, Any]:
        """What goes into a result's metadata about this stage: its name and config.

        The :class:`~fieldsdk.Pipeline` adds the package and version it was registered from.
        """
        return {"name": self.name, "config": self.config.model_dump(mode="json")}


def config_error(kind: str, name: str, config_cls: type[BaseModel], exc: ValidationError) -> PluginError:
    """One-line :class:`PluginError` for a config that failed validation, listing the fields."""
    e = exc.errors()[0]
    loc = e["loc"]
    # ('mirror', 'bool'): pydantic names the branch of a union it tried; the user wrote 'mirror'
    field = str(loc[0]) if loc and loc[0] in config_cls.model_fields else setting_location(loc) or "(config)"
    close = (difflib.get_close_matches(field, list(config_cls.model_fields), n=1)
             if e["type"] == "extra_forbidden" else [])
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    fields = ", ".join(f"{n}: {type_name(f.annotation)} = {f.default!r}" if not f.is_required()
                       else f"{n}: {type_name(f.annotation)} (required)"
                       for n, f in config_cls.model_fields.items()) or "(none)"
    got = "" if e["type"] in ("missing", "extra_forbidden") else f", got {e.get('input')!r}"
    return PluginError(f"{kind} '{name}' config field '{field}'{hint}: {e['msg']}{got}; its fields are: {fields}")


def type_name(annotation: Any) -> str:
    """Readable name of a config field's type annotation (``float``, ``Literal['a', 'b']``)."""
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


@dataclass
class RootEstimate:
    """Per player-frame root positions in camera axes.

    Attributes:
        root_cam: ``(T, N, 3)`` metres, NaN where invalid.
        code: ``(T, N)`` uint8 :class:`~fieldsdk.core.validity.Invalid` codes (0 = valid).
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

    def listed_names(self, path: Path) -> list[str]:
        """The names at ``path`` without checking that each sequence is complete (``--keep-going`` plans
        them all and lets an incomplete one fail on its own); the default: :meth:`sequence_names`."""
        return self.sequence_names(path)

    def open(self, path: Path) -> "OpenedInput":
        """``path`` bound to this source: its sequence names and a reader.

        The default asks :meth:`sequence_names` once; a single-document format overrides it
        to parse the document once and serve names and data from that.
        """
        path = Path(path)
        return OpenedInput(self, path, self.sequence_names(path), lambda name: self.read(path, name))


class OpenedInput:
    """A pose source bound to one input path: the sequences it holds, read one at a time.

    :meth:`fieldsdk.Pipeline.open` resolves the source once; ``run_all`` then reads through
    this object, so nothing is detected or parsed twice.
    """

    def __init__(self, source: PoseSource, path: Path, names: list[str],
                 reader: Callable[[str], Sequence]) -> None:
        self.source, self.path, self.names, self._reader = source, Path(path), list(names), reader

    def read(self, name: str) -> Sequence:
        """The sequence ``name`` (one of :attr:`names`)."""
        return self._reader(name)

    def __iter__(self) -> Iterator[Sequence]:
        return (self.read(n) for n in self.names)

    def __repr__(self) -> str:
        return f"OpenedInput({self.source.name!r}, {str(self.path)!r}, {len(self.names)} sequence(s))"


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


class Smoother(Stage):
    """Temporal smoothing of the refined root along each track (after any refiner).

    A smoother that needs whole tracks can still stream (bounded memory) by returning a
    :class:`SmootherStream` from :meth:`stream`; one that returns None and declares no
    ``context_frames`` gets the whole clip as one chunk.
    """

    kind: ClassVar[str] = "smoother"

    def smooth(self, sequence: Sequence, estimate: RootEstimate) -> RootEstimate:
        raise NotImplementedError

    def stream(self, frames: int, tracks: int, fps: float) -> "SmootherStream | None":
        """A streaming form of :meth:`smooth` over a clip of ``frames`` frames, or None."""
        return None


class SmootherStream:
    """:meth:`Smoother.smooth` of one clip fed in chunks (``fieldsdk.streaming`` drives it).

    First every chunk of the refined estimate is given to :meth:`observe`, in frame order;
    then :meth:`results` yields the smoothed estimate in frame order, in blocks of its choice.
    :meth:`close` frees what it holds (it is called whatever happens).
    """

    def observe(self, start: int, cameras: Cameras, estimate: RootEstimate) -> None:
        raise NotImplementedError

    def results(self, read: Callable[[slice], Sequence], chunk: int) -> Iterator[tuple[int, Sequence, RootEstimate]]:
        """``(start, frames [start, start + n) as read by read, their smoothed estimate)``."""
        raise NotImplementedError

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class StageKind:
    """One kind of stage: its base class, the hook that registers it and its Pipeline field.

    Everything that enumerates stage kinds — the hook specs' names, the registry, the
    :class:`~fieldsdk.Pipeline`'s fields (``{field}`` and ``{field}_config``) and the CLI's
    ``--kind`` choices and ``run`` options — reads :data:`STAGE_KINDS`.
    """

    kind: str
    base: type[Stage]
    hook: str
    field: str
    default: str | None
    help: str
    #: the CLI's short options for ``fieldsdk run`` (name, config), or None for long only
    short: tuple[str, str] | None = None


#: The stage kinds, in the order the pipeline runs them.
STAGE_KINDS: tuple[StageKind, ...] = (
    StageKind("pose-source", PoseSource, "register_pose_sources", "pose_source", "auto",
              "pose-source plugin, or 'auto' to pick by path"),
    StageKind("calibration-source", CalibrationSource, "register_calibration_sources", "calibration_source",
              None, "calibration-source plugin overriding the cameras (needs calibration_path)"),
    StageKind("initializer", Initializer, "register_initializers", "initializer", "ray-ground",
              "initializer plugin (geometric root)", ("-i", "-I")),
    StageKind("refiner", Refiner, "register_refiners", "refiner", "none",
              "refiner plugin (learned residual)", ("-r", "-R")),
    StageKind("smoother", Smoother, "register_smoothers", "smoother", "rts",
              "smoother plugin (temporal smoothing of the refined root along each track)"),
)

STAGE_BASES: dict[str, type[Stage]] = {k.kind: k.base for k in STAGE_KINDS}
KIND_NAMES: tuple[str, ...] = tuple(k.kind for k in STAGE_KINDS)
