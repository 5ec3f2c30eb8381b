"""The cross-family protocol (issue 11): the observation-model families a refiner trains on, the held-out ones, the test sets.

Each *kind* of upstream output has its families (:mod:`fieldsdk.synth.families`): 2D
keypoints, relative 3D pose, boxes, the camera (the simulated ``operator`` or ``real`` FIFA
camera rigs) and the motion (``procedural`` or ``mocap``, DeepMimic motion capture). A
:class:`Protocol` names, per kind, the families used in training (a domain-randomised
training set draws one per clip from them) and the held-out ones, and the evaluation sets:
each set fixes one family per kind (or ``randomise`` over the training families) and is
*out-of-family* when any of its families is held out. :func:`default_protocol` is the one
``docs/accuracy.md`` measured. Real camera files and motion capture are optional
(:func:`find_real_data`): sets that need them are skipped, with the reason, when absent.
Each ordinary set with a held-out 2D, 3D or box family gets an in-family *twin* (``NAME,
twin``: the same seed, camera and motion with training observation families), so that the
report measures what the held-out families cost on the same clips (``twins = false`` off).

A protocol file is TOML of :class:`Protocol` (what it leaves out keeps the default)::

    sequences = 4                  # clips per set
    [train]
    family2d = ["independent", "drift"]
    box = ["tight"]
    [held_out]
    family2d = ["heatmap"]
    box = ["padded"]
    [training]
    sequences = 48
    overrides = {"init_weights" = "tcn_paper", "optim.epochs" = 10}    # replaces the default overrides
    [[sets]]
    name = "in-family"
    seed = 8
    [[sets]]
    name = "heatmap + padded"
    seed = 30
    family2d = "heatmap"
    box = "padded"
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from fieldsdk.core.errors import InputError, setting_location, setting_message
from fieldsdk.synth.config import OBSERVATION_MODELS, MotionConfig, NoiseConfig, SynthConfig
from fieldsdk.synth.families import BOX_CONVENTIONS, FAMILIES_2D, FAMILIES_3D

#: the families of each kind
KINDS: dict[str, tuple[str, ...]] = {"family2d": FAMILIES_2D, "family3d": FAMILIES_3D, "box": BOX_CONVENTIONS,
                                     "camera": ("operator", "real"), "motion": ("procedural", "mocap"),
                                     "observations": OBSERVATION_MODELS}
KIND_LABELS = {"family2d": "2D keypoints", "family3d": "relative 3D pose", "box": "boxes", "camera": "camera",
               "motion": "motion", "observations": "observation model"}
#: the kinds the simulator can draw per clip (``randomise``); camera, motion and the observation model are per data set
NOISE_KINDS = ("family2d", "family3d", "box")
#: the kinds whose held-out value a twin replaces (the observation errors; camera and motion stay)
TWIN_KINDS = NOISE_KINDS + ("observations",)
RANDOMISE = "randomise"
#: the real data: ``$FIELDSDK_SHARED_DATA``, default ``../shared/data`` (from the working directory)
SHARED_DATA_ENV = "FIELDSDK_SHARED_DATA"
CAMERAS_SUBDIR = Path("fifa-light-2026") / "cameras"
MOTIONS_SUBDIR = Path("motions") / "deepmimic"
#: jumps per player-minute of the default protocol's airborne sets (the simulator's default: 0.25)
AIRBORNE_JUMP_RATE = 4.0
HINT = f"pass --shared-data DIR or set {SHARED_DATA_ENV} to the real data directory"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _check_families(kind: str, names: list[str]) -> list[str]:
    for n in names:
        if n not in KINDS[kind]:
            raise ValueError(f"unknown {KIND_LABELS[kind]} family '{n}' (known: {', '.join(KINDS[kind])})")
    if len(set(names)) != len(names):
        raise ValueError(f"{KIND_LABELS[kind]}: a family is listed twice in {names}")
    return names


class _FamiliesPerKind(_Strict):
    """A list of family names for each kind, each checked against the known ones."""

    @field_validator(*KINDS, check_fields=False)
    @classmethod
    def _known(cls, v: list[str], info) -> list[str]:
        return _check_families(info.field_name, v)


class TrainFamilies(_FamiliesPerKind):
    """The families of each kind used in training (the ``randomise`` pools of the training set)."""

    family2d: list[str] = Field(default_factory=lambda: ["independent", "heatmap"])
    family3d: list[str] = Field(default_factory=lambda: ["orient-scale", "depth-scale", "orientation"])
    box: list[str] = Field(default_factory=lambda: ["tight", "padded"])
    camera: list[str] = Field(default_factory=lambda: ["operator"])
    motion: list[str] = Field(default_factory=lambda: ["procedural"])
    observations: list[str] = Field(default_factory=lambda: ["families"])


class HeldOutFamilies(_FamiliesPerKind):
    """The families of each kind no training set sees."""

    family2d: list[str] = Field(default_factory=lambda: ["drift"])
    family3d: list[str] = Field(default_factory=lambda: ["bone-bias"])
    box: list[str] = Field(default_factory=lambda: ["broadcast"])
    camera: list[str] = Field(default_factory=lambda: ["real"])
    motion: list[str] = Field(default_factory=lambda: ["mocap"])
    observations: list[str] = Field(default_factory=lambda: ["blind", "blind2"])


class EvalSet(_Strict):
    """One evaluation data set: a family per kind (unset: the first training family), its seed and size."""

    name: str = Field(min_length=1)
    seed: int
    family2d: str | None = None
    family3d: str | None = None
    box: str | None = None
    camera: str | None = None
    motion: str | None = None
    observations: str | None = Field(None, description=(
        "families (the simulator's), blind (fieldsdk.synth.blind, written without reading them) or blind2 "
        "(fieldsdk.synth.blind2, written without reading the families or blind); a held-out model replaces "
        "the 2D, 3D and box families"))
    sequences: int | None = Field(None, ge=1, description="clips (unset: the protocol's)")
    frames: int | None = Field(None, ge=2, description="frames per clip (unset: the protocol's)")
    jump_rate_per_min: float | None = Field(None, ge=0, description=(
        "jumps per player-minute (unset: the simulator's, 0.25); the airborne sets raise it so that the "
        "airborne target rests on enough flights"))
    proportion_sd: float | None = Field(None, ge=0, le=0.2, description=(
        "sd of each player's own leg, arm and trunk lengths (players.proportion_sd; unset: the "
        "simulator's default, 0 — every player the same proportions)"))
    twin_of: str | None = Field(None, description=(
        "the set this one is the in-family twin of: the same seed, camera, motion and size, its held-out "
        "observation families (2D, 3D, boxes) replaced by the first training family (derived: Protocol.twins)"))

    def family(self, kind: str) -> str:
        value = getattr(self, kind)
        assert value is not None, "resolved by Protocol"
        return value


class TrainingPlan(_Strict):
    """The domain-randomised training set and the ``fieldsdk train`` run on it."""

    sequences: int = Field(96, ge=3, description="clips, split match-disjoint into train/val/test")
    frames: int = Field(500, ge=2)
    seed: int = 31
    clips_per_rig: int = Field(2, ge=1)
    config: str = Field("tcn_finetune", description="training config (a built-in name or a TOML file)")
    overrides: dict[str, Any] = Field(default_factory=lambda: {
        "init_weights": "tcn_paper", "data.max_val_sequences": 6, "optim.batch_size": 128, "optim.lr": 3e-4,
        "optim.steps_per_epoch": 100, "optim.epochs": 40, "optim.warmup_steps": 50, "optim.patience": 8,
        "optim.time_limit_min": 42}, description="dotted-key overrides of the config (fieldsdk train --set)")


class Protocol(_Strict):
    """Training families, held-out families and evaluation sets; see the module docstring."""

    train: TrainFamilies = Field(default_factory=TrainFamilies)
    held_out: HeldOutFamilies = Field(default_factory=HeldOutFamilies)
    sequences: int = Field(6, ge=1, description="clips per evaluation set")
    frames: int = Field(500, ge=2, description="frames per clip of an evaluation set")
    seed: int = Field(20, description="seed of the first derived set (each next one +1)")
    sets: list[EvalSet] = Field(default_factory=list, description=(
        "evaluation sets (empty: derived: in-family, randomised, one per held-out family, all held out)"))
    training: TrainingPlan = Field(default_factory=TrainingPlan)
    twins: bool = Field(True, description=(
        "add an in-family twin after each ordinary set with a held-out 2D, 3D or box family: the same clips "
        "(seed, camera, motion) with training observation families, so that what the held-out families cost "
        "is measured paired, player-frame by player-frame"))

    @model_validator(mode="after")
    def _consistent(self) -> "Protocol":
        for kind in KINDS:
            tr, ho = getattr(self.train, kind), getattr(self.held_out, kind)
            if not tr:
                raise ValueError(f"train.{kind}: needs at least one {KIND_LABELS[kind]} family")
            both = sorted(set(tr) & set(ho))
            if both:
                raise ValueError(f"{kind}: {', '.join(both)} is both a training and a held-out family")
            if kind not in NOISE_KINDS and len(tr) != 1:
                raise ValueError(f"train.{kind}: the simulator uses one {kind} mode per data set, so training "
                                 f"takes exactly one of {', '.join(KINDS[kind])} (got {tr})")
        if not self.sets:
            self.sets = self._derived_sets()
        for s in self.sets:
            for kind in KINDS:
                v = getattr(s, kind)
                if v is None:
                    setattr(s, kind, getattr(self.train, kind)[0])
                elif v == RANDOMISE and kind in NOISE_KINDS:
                    continue
                elif v not in getattr(self.train, kind) + getattr(self.held_out, kind):
                    extra = f", or {RANDOMISE}" if kind in NOISE_KINDS else ""
                    raise ValueError(
                        f"set '{s.name}': {kind} '{v}' is neither a training family "
                        f"({', '.join(getattr(self.train, kind))}) nor a held-out one "
                        f"({', '.join(getattr(self.held_out, kind)) or 'none'}){extra}")
        if self.twins:
            self.sets = self._with_twins()
        for s in self.sets:
            if s.twin_of is not None and not any(t.name == s.twin_of for t in self.sets):
                raise ValueError(f"set '{s.name}': twin_of '{s.twin_of}' is not a set of this protocol")
        names = [s.name for s in self.sets]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"sets: the name {', '.join(dup)} is used twice")
        if not any(not self.held_out_in(s) and s.twin_of is None for s in self.sets):
            raise ValueError("sets: needs an in-family set (every family among the training ones)")
        return self

    def _derived_sets(self) -> list[EvalSet]:
        out = [EvalSet(name="in-family", seed=self.seed)]
        if any(len(getattr(self.train, k)) > 1 for k in NOISE_KINDS):
            out.append(EvalSet(name="randomised", seed=self.seed + 1,
                               **{k: RANDOMISE for k in NOISE_KINDS if len(getattr(self.train, k)) > 1}))
        held = [(k, f) for k in KINDS for f in getattr(self.held_out, k)]
        out += [EvalSet(name=f, seed=self.seed + len(out) + i, **{k: f}) for i, (k, f) in enumerate(held)]
        # a held-out observation model replaces the families, so "all held out" combines the others
        firsts = {k: getattr(self.held_out, k)[0] for k in KINDS if getattr(self.held_out, k) and k != "observations"}
        if len(firsts) > 1:
            out.append(EvalSet(name="all held out", seed=self.seed + len(out), **firsts))
        return out

    def _with_twins(self) -> list[EvalSet]:
        """The sets, each ordinary one with a held-out observation family followed by its twin (unless present)."""
        out = []
        for s in self.sets:
            out.append(s)
            held = [k for k in TWIN_KINDS if s.family(k) in getattr(self.held_out, k)]
            if not held or s.twin_of is not None or s.jump_rate_per_min is not None:
                continue
            name = twin_name(s.name)
            if any(t.name == name for t in self.sets):
                continue
            fam = {k: getattr(self.train, k)[0] if k in held else s.family(k) for k in KINDS}
            out.append(EvalSet(name=name, seed=s.seed, sequences=s.sequences, frames=s.frames, twin_of=s.name,
                               proportion_sd=s.proportion_sd, **fam))
        return out

    def twin(self, s: EvalSet) -> EvalSet | None:
        """The in-family twin of set ``s`` (None: it has none)."""
        return next((t for t in self.sets if t.twin_of == s.name), None)

    # -- per set ------------------------------------------------------------------------------
    def held_out_in(self, s: EvalSet) -> list[str]:
        """``kind=family`` of each held-out family the set uses (empty: an in-family set)."""
        return [f"{k}={s.family(k)}" for k in KINDS if s.family(k) in getattr(self.held_out, k)]

    @property
    def reference(self) -> EvalSet:
        """The in-family set the others are compared with: ``in-family`` or the first in-family set."""
        ins = [s for s in self.sets if not self.held_out_in(s) and s.twin_of is None]
        return next((s for s in ins if s.name == "in-family"), ins[0])

    def size(self, s: EvalSet) -> tuple[int, int]:
        """``(clips, frames)`` of a set."""
        return s.sequences or self.sequences, s.frames or self.frames

    def noise(self, families: dict[str, str]) -> NoiseConfig:
        """The simulator's observation model for one family per noise kind (``randomise``: the training pools)."""
        return NoiseConfig(family2d=families["family2d"], family3d=families["family3d"], box=families["box"],
                           pool2d=self.train.family2d, pool3d=self.train.family3d, pool_box=self.train.box,
                           model=families.get("observations", "families"))

    def synth_config(self, families: dict[str, str], frames: int, real: "RealData",
                     jump_rate_per_min: float | None = None, proportion_sd: float | None = None) -> SynthConfig:
        """The complete simulator config of a data set with these families (real data paths resolved)."""
        cfg = SynthConfig(frames=frames, noise=self.noise(families))
        if jump_rate_per_min is not None:
            cfg.players.jump_rate_per_min = jump_rate_per_min
        if proportion_sd is not None:
            cfg.players.proportion_sd = proportion_sd
        if families["camera"] == "real":
            cfg.cameras_dir = real.require("cameras")
        if families["motion"] == "mocap":
            cfg.motion = MotionConfig(source="mocap", motions_dir=real.require("motions"))
        return cfg

    def training_families(self) -> dict[str, str]:
        """The training set's families: ``randomise`` over each pool of more than one family."""
        return {k: (RANDOMISE if k in NOISE_KINDS and len(getattr(self.train, k)) > 1 else getattr(self.train, k)[0])
                for k in KINDS}

    def quick(self) -> "Protocol":
        """The same protocol on tiny data and a few training steps (``--quick``)."""
        sets = [s.model_copy(update={"sequences": None, "frames": None}) for s in self.sets]
        training = self.training.model_copy(update={
            "sequences": 6, "frames": 60, "overrides": {
                **self.training.overrides, "data.max_val_sequences": 1, "optim.batch_size": 32,
                "optim.steps_per_epoch": 2, "optim.epochs": 1, "optim.warmup_steps": 0,
                "optim.time_limit_min": None}})
        return self.model_copy(update={"sequences": 2, "frames": 60, "sets": sets, "training": training})


def twin_name(name: str) -> str:
    """The name of set ``name``'s in-family twin."""
    return f"{name}, twin"


def default_protocol() -> Protocol:
    """The protocol of ``docs/accuracy.md`` (cross-family generalisation), its seeds included."""
    return Protocol(sets=[
        EvalSet(name="in-family", seed=8),
        EvalSet(name="randomised", seed=12, family2d=RANDOMISE, family3d=RANDOMISE, box=RANDOMISE),
        EvalSet(name="drift", seed=21, family2d="drift"),
        EvalSet(name="bone-bias", seed=22, family3d="bone-bias"),
        EvalSet(name="padded", seed=23, box="padded"),
        EvalSet(name="all held out + real rigs + mocap", seed=25, family2d="drift", family3d="bone-bias",
                box="padded", camera="real", motion="mocap"),
        # the same observation families on the operator camera with procedural motion: the worst case
        # measured (docs/accuracy.md, "Which combination of held-out families costs most")
        EvalSet(name="all held out", seed=26, family2d="drift", family3d="bone-bias", box="padded"),
        # an observation model written apart from the families (fieldsdk.synth.blind), on the real rigs
        # with motion capture and on the operator camera
        EvalSet(name="blind + real rigs + mocap", seed=27, observations="blind", camera="real", motion="mocap"),
        EvalSet(name="blind", seed=28, observations="blind"),
        # a second one (fieldsdk.synth.blind2: a bottom-up pipeline, written without reading the
        # families or the first), the same two ways
        EvalSet(name="blind2 + real rigs + mocap", seed=29, observations="blind2", camera="real", motion="mocap"),
        EvalSet(name="blind2", seed=30, observations="blind2"),
        # boxes of the real FIFA broadcast convention (taller on the player, smooth; the box family
        # ``broadcast``), on the hardest set's real rigs and motions and on the operator camera
        EvalSet(name="broadcast + real rigs + mocap", seed=25, box="broadcast", camera="real", motion="mocap"),
        EvalSet(name="broadcast", seed=41, box="broadcast"),
        # the airborne sets: the held-out sets again with 16x the jumps (550-750 airborne
        # player-frames each where the sets above have 19-137), for the airborne target
        EvalSet(name="drift, jumps", seed=31, family2d="drift", jump_rate_per_min=AIRBORNE_JUMP_RATE),
        EvalSet(name="bone-bias, jumps", seed=32, family3d="bone-bias", jump_rate_per_min=AIRBORNE_JUMP_RATE),
        EvalSet(name="all held out + real rigs + mocap, jumps", seed=35, family2d="drift", family3d="bone-bias",
                box="padded", camera="real", motion="mocap", jump_rate_per_min=AIRBORNE_JUMP_RATE),
    ])


def load_protocol(path: str | Path | None) -> Protocol:
    """A protocol from a TOML file (None: :func:`default_protocol`), errors naming the file and field."""
    if path is None:
        return default_protocol()
    p = Path(path)
    try:
        raw = p.read_bytes()
        data = tomllib.loads(raw.decode("utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read the protocol ({exc.strerror or exc})", file=str(p)) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start} cannot be decoded); "
                         "expected a TOML protocol", file=str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", file=str(p)) from None
    return validate_protocol(data, source=str(p))


def validate_protocol(data: dict[str, Any], source: str | None = None) -> Protocol:
    """:class:`Protocol` from a dict, a pydantic error turned into one :class:`InputError` line."""
    try:
        return Protocol.model_validate(data)
    except ValidationError as exc:
        e = exc.errors()[0]
        raise InputError(setting_message(e), file=source, field=setting_location(e["loc"]) or None) from None


@dataclass(frozen=True)
class RealData:
    """Where the real camera files and motion capture are, and why a missing part is missing."""

    root: Path
    cameras: Path | None
    motions: Path | None
    missing: dict[str, str] = field(default_factory=dict)

    def require(self, part: str) -> Path:
        path = getattr(self, part)
        if path is None:
            raise InputError(f"{self.missing[part]} ({HINT})")
        return path

    def why_not(self, families: dict[str, str]) -> str | None:
        """Why a data set with these families cannot be made here (None: it can)."""
        need = [p for p, ok in (("cameras", families["camera"] == "real"), ("motions", families["motion"] == "mocap"))
                if ok and getattr(self, p) is None]
        if not need:
            return None
        return "; ".join(self.missing[p] for p in need) + f" ({HINT})"


def find_real_data(shared: str | Path | None = None) -> RealData:
    """The real data directory: ``shared``, else ``$FIELDSDK_SHARED_DATA``, else ``../shared/data``."""
    root = Path(shared if shared is not None else os.environ.get(SHARED_DATA_ENV) or Path("..") / "shared" / "data")
    cams, mocap = root / CAMERAS_SUBDIR, root / MOTIONS_SUBDIR
    missing = {}
    if not any(cams.glob("*.npz")):
        missing["cameras"] = f"no real FIFA camera files (*.npz) under {cams}"
    if not any(mocap.glob("*.txt")):
        missing["motions"] = f"no DeepMimic motion-capture clips (*.txt) under {mocap}"
    return RealData(root, None if "cameras" in missing else cams.resolve(),
                    None if "motions" in missing else mocap.resolve(), missing)
