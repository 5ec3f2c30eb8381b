"""``fieldsdk study --cross-family``: simulate the protocol's sets, train (or take) the refiners, evaluate every pipeline.

:func:`run_cross_family` carries out a :class:`CrossFamilyPlan`:

1. **data** — every evaluation set of the :class:`~fieldsdk.evaluation.cross_family.protocol.Protocol`
   and the domain-randomised training set are simulated under ``DATA/`` (resumable: a set
   whose ``synth_manifest.json`` records the same settings is reused); sets that need real
   camera files or motion capture that are not here are skipped with the reason;
2. **models** — the refiner is trained with :mod:`fieldsdk.training` on the training set
   (reused when ``RUNS/trained`` holds a finished run of the same config), or the given
   ``LABEL=REFINER[:WEIGHTS]`` models are taken as they are;
3. **evaluation** — geometry only and each model, each with each smoother, on every set:
   per player-frame errors (:func:`fieldsdk.evaluation.paired.player_frame_errors`), paired
   within a set. :mod:`fieldsdk.evaluation.cross_family.report` turns them into the report.

Everything is simulator data; the report says so.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pydantic import ValidationError

from fieldsdk.core.errors import FieldsdkError, InputError
from fieldsdk.core.threads import torch_threads
from fieldsdk.evaluation.cross_family.protocol import (KINDS, EvalSet, Protocol, RealData, default_protocol,
                                                       find_real_data)
from fieldsdk.evaluation.paired import Errors, player_frame_errors
from fieldsdk.evaluation.paper_study import git_commit
from fieldsdk.pipeline import Pipeline
from fieldsdk.refiners.weights import load_model, shipped_variants
from fieldsdk.evaluation.study import ModelRow
from fieldsdk.synth.config import SynthConfig
from fieldsdk.synth.dataset import generate_dataset
from fieldsdk.training import load_config
from fieldsdk.training import train as run_training
from fieldsdk.training.trainer import clear_run

GEOMETRY = "geometry"
#: the second geometry-only row: the whole skeleton fitted to its rays (``skeleton-fit``), the
#: strongest geometry measured; the refiners are also compared with it (not one of issue 11's targets)
GEOMETRY_FIT = "skeleton-fit geometry"
GEOMETRIES = (GEOMETRY, GEOMETRY_FIT)
TRAINED = "trained"
#: the training set's directory under DATA (the evaluation sets are DATA/<set name, slugged>)
TRAINING_DIR = "train"


@dataclass(frozen=True)
class Model:
    """One refiner row: its label, the refiner plugin and its config (weights file or shipped variant)."""

    label: str
    refiner: str
    config: dict[str, Any] = field(default_factory=dict)


def parse_model(text: str) -> Model:
    """``LABEL=REFINER[:WEIGHTS][@KEY=VALUE,...]`` (or ``REFINER[:WEIGHTS]``); WEIGHTS is a file or a
    shipped variant name; after ``@``, this row's refiner options (as ``fieldsdk evaluate -r``)."""
    options = dict(ModelRow.parse(text).options)
    spec_text = text.partition("@")[0]
    label, eq, rest = spec_text.partition("=")
    spec = rest if eq else label
    name, _, weights = spec.partition(":")
    label, name = label.strip(), name.strip()
    if not label or not name:
        raise InputError(f"'{text}' is not LABEL=REFINER[:WEIGHTS] (e.g. tcn=tcn, or 'tcn (paper)=tcn:paper')",
                         field="--model")
    if label in GEOMETRIES:
        raise InputError(f"'{label}' is a geometry-only row; name the model otherwise", field="--model")
    if not weights:
        return Model(label, name, options)
    if Path(weights).is_file():
        return Model(label, name, {**options, "weights": str(Path(weights).resolve())})
    if weights in shipped_variants(name):
        return Model(label, name, {**options, "variant": weights})
    known = ", ".join(shipped_variants(name)) or "none"
    raise InputError(f"'{text}': {weights} is neither a weights file nor a shipped variant of {name} "
                     f"(shipped variants: {known})", field="--model")


@dataclass
class CrossFamilyPlan:
    """What the cross-family study does; every field is recorded in the report."""

    out: Path
    data: Path | None = None                        #: data sets (default: OUT/data)
    runs: Path | None = None                        #: training runs (default: OUT/runs)
    protocol: Protocol = field(default_factory=default_protocol)
    models: list[Model] = field(default_factory=list)   #: given models; empty: train one
    train: bool | None = None                       #: train a refiner (None: when no models are given)
    train_config: str | None = None                 #: default: the protocol's
    train_overrides: dict[str, Any] = field(default_factory=dict)   #: on top of the protocol's
    smoothers: list[str] = field(default_factory=lambda: ["rts"])   #: besides ``none``
    sequences: int | None = None                    #: clips per evaluation set (default: the protocol's)
    frames: int | None = None
    shared_data: Path | None = None                 #: real data directory (default: find_real_data's)
    n_boot: int = 2000
    quick: bool = False
    command: str = ""
    commit: str = ""

    @property
    def data_dir(self) -> Path:
        return Path(self.data) if self.data is not None else Path(self.out) / "data"

    @property
    def runs_dir(self) -> Path:
        return Path(self.runs) if self.runs is not None else Path(self.out) / "runs"

    @property
    def trains(self) -> bool:
        return not self.models if self.train is None else self.train


@dataclass
class SetResult:
    """One evaluation set: what it is, where, and each pipeline's per player-frame errors."""

    set: EvalSet
    families: dict[str, str]
    held_out: list[str]
    dir: Path
    reused: bool
    errors: dict[tuple[str, str], Errors]


@dataclass
class CrossFamilyResults:
    """Everything the report shows."""

    plan: CrossFamilyPlan
    protocol: Protocol
    sets: dict[str, SetResult]
    skipped: dict[str, str]                          #: set name -> why it was not made
    models: dict[str, dict[str, Any]]                #: label -> refiner, config, training record
    smoothers: list[str]
    real: RealData
    timings: dict[str, float]


# -- data ------------------------------------------------------------------------------------
def dataset_settings(cfg: SynthConfig, n: int, frames: int, seed: int, split: bool = False,
                     clips_per_rig: int = 2) -> dict[str, Any]:
    """What a finished set's ``synth_manifest.json`` records of how it was made (compared to reuse it)."""
    cfg = cfg.model_copy(update={"frames": int(frames)})
    return {"seed": int(seed), "n_sequences": int(n), "frames": int(frames), "split": bool(split),
            "clips_per_rig": int(clips_per_rig), "config": json.loads(cfg.model_dump_json())}


def complete_dataset(path: Path, settings: dict[str, Any]) -> bool:
    """Whether ``path`` holds a finished simulated data set made with exactly ``settings``."""
    manifest = Path(path) / "synth_manifest.json"
    if not manifest.is_file():
        return False
    try:
        m = json.loads(manifest.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    made = dict(m)
    if isinstance(m.get("config"), dict):
        # a set made before a config field was added has that field at its default, which reproduces
        # it (new fields default to "as before"): compare the completed config, not the raw record
        try:
            made["config"] = json.loads(SynthConfig.model_validate(m["config"]).model_dump_json())
        except ValidationError:
            return False
    return all(made.get(k) == v for k, v in settings.items())


def ensure_dataset(path: Path, cfg: SynthConfig, n: int, frames: int, seed: int, *, split: bool = False,
                   clips_per_rig: int = 2, progress: bool = True, log: Callable[[str], None] = print) -> bool:
    """Simulate the data set into ``path`` unless it is already there, complete, with these settings.

    Returns True when it was reused. A set is written into ``path.partial`` and moved into
    place when complete, so an interrupted run leaves no half set that looks finished.
    """
    path = Path(path)
    cfg = cfg.model_copy(update={"frames": int(frames)})
    settings = dataset_settings(cfg, n, frames, seed, split, clips_per_rig)
    if complete_dataset(path, settings):
        log(f"{path}: complete with the same settings, reused")
        return True
    if path.exists() and not (path / "synth_manifest.json").is_file() and any(path.iterdir()):
        raise InputError("exists and is not a simulated data set (no synth_manifest.json); remove it or "
                         "choose another --data directory", file=str(path))
    if path.exists():
        log(f"{path}: made with other settings, simulating it again")
    tmp = path.with_name(path.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    generate_dataset(tmp, n_sequences=n, frames=frames, seed=seed, split=split, config=cfg,
                     clips_per_rig=clips_per_rig, progress=progress)
    _finish_manifest(tmp, path, clips_per_rig)
    shutil.rmtree(path, ignore_errors=True)
    tmp.rename(path)
    return False


def _finish_manifest(tmp: Path, final: Path, clips_per_rig: int) -> None:
    """The manifest names the final directories (not the ``.partial`` ones) and the clips per rig."""
    p = tmp / "synth_manifest.json"
    m = json.loads(p.read_text())
    m["clips_per_rig"] = int(clips_per_rig)
    for part in m.get("splits", {}).values():
        part["dir"] = str(final / Path(part["dir"]).relative_to(tmp))
    p.write_text(json.dumps(m, indent=1))


def _slug(name: str) -> str:
    out = "".join(c if c.isalnum() or c in "-_." else "-" for c in name.lower())
    return "-".join(p for p in out.split("-") if p) or "set"


# -- models ----------------------------------------------------------------------------------
RUN_RECORD = "cross_family_training.json"


def train_refiner(plan: CrossFamilyPlan, protocol: Protocol, real: RealData, *, progress: bool,
                  log: Callable[[str], None]) -> tuple[Model, dict[str, Any]]:
    """The domain-randomised training set (simulated if needed) and a refiner trained on it (or reused).

    ``RUNS/trained/cross_family_training.json`` records the training config and data settings:
    a finished run of the same is reused, an interrupted one resumed, anything else trained anew.
    """
    fam = protocol.training_families()
    why = real.why_not(fam)
    if why:
        raise InputError(f"the protocol trains on real data that is not here: {why}; or pass --model to "
                         "evaluate given weights without training")
    tp = protocol.training
    overrides = {**tp.overrides, **plan.train_overrides}
    cfg = load_config(plan.train_config or tp.config, overrides)        # a bad config fails before any work
    root = plan.data_dir / TRAINING_DIR
    synth = protocol.synth_config(fam, tp.frames, real)
    reused = ensure_dataset(root, synth, tp.sequences, tp.frames, tp.seed, split=True,
                            clips_per_rig=tp.clips_per_rig, progress=progress, log=log)
    run = plan.runs_dir / TRAINED
    want = {"config": cfg.model_dump(mode="json"),
            "data": dataset_settings(synth, tp.sequences, tp.frames, tp.seed, True, tp.clips_per_rig)}
    try:
        prev = json.loads((run / RUN_RECORD).read_text())
    except (OSError, json.JSONDecodeError):
        prev = {}
    same = {k: prev.get(k) for k in want} == want
    record: dict[str, Any] = {"config": plan.train_config or tp.config, "overrides": overrides,
                              "data": str(root), "data_reused": reused, "run": str(run)}
    t0 = time.perf_counter()
    if same and prev.get("finished") and (run / "model.safetensors").is_file():
        log(f"{run}: finished run of the same config and data, reused")
        record["reused"] = True
    else:
        log(f"training {cfg.arch} ({record['config']}) on {root}" + (" (resuming)" if same else ""))
        run.mkdir(parents=True, exist_ok=True)
        if not same:
            clear_run(run)                   # another config or data: the study trains it afresh
        (run / RUN_RECORD).write_text(json.dumps({**want, "finished": False}, indent=1))
        run_training(cfg, root, run, resume=same, progress=progress, log=log)
        (run / RUN_RECORD).write_text(json.dumps({**want, "finished": True}, indent=1))
        record["reused"] = False
    record["wall_s"] = time.perf_counter() - t0
    meta = load_model(run / "model.safetensors").metadata
    t = meta.get("training", {})
    record.update(best_epoch=t.get("epoch"), epochs_run=t.get("epochs_run"),
                  val_root_error_cm=meta.get("metrics", {}).get("val_root_error_cm"),
                  train_sequences=len(t.get("train_data", {}).get("sequences", []) or []))
    return Model(TRAINED, cfg.arch, {"weights": str((run / "model.safetensors").resolve())}), record


def check_pipelines(models: list[Model], smoothers: list[str]) -> None:
    """Every refiner and smoother resolves (unknown plugin, missing weights) before any work is done."""
    for m in models:
        try:
            Pipeline(initializer="ray-ground", refiner=m.refiner, refiner_config=dict(m.config))
        except FieldsdkError as exc:
            raise InputError(f"model '{m.label}': {exc}", field="--model") from None
    for s in smoothers:
        try:
            Pipeline(initializer="ray-ground", refiner="none", smoother=s)
        except FieldsdkError as exc:
            raise InputError(str(exc), field="--smoother") from None


def check_sets(protocol: Protocol, real: RealData) -> None:
    """Each set gets a directory of its own (not the training set's) and the in-family reference can be made."""
    dirs: dict[str, str] = {}
    for s in protocol.sets:
        d = _slug(s.name)
        if d == TRAINING_DIR or d in dirs:
            other = f"set '{dirs[d]}'" if d in dirs else "the training set"
            raise InputError(f"sets: '{s.name}' would share the directory {d}/ with {other}; rename it")
        dirs[d] = s.name
    ref = protocol.reference
    why = real.why_not({k: ref.family(k) for k in KINDS})
    if why:
        raise InputError(f"the in-family reference set '{ref.name}' cannot be made here: {why}")


# -- the study --------------------------------------------------------------------------------
def resolved_protocol(plan: CrossFamilyPlan) -> Protocol:
    """The plan's protocol with ``--quick``, ``--sequences`` and ``--frames`` applied."""
    p = plan.protocol.quick() if plan.quick else plan.protocol
    if plan.sequences is not None or plan.frames is not None:
        sets = [s.model_copy(update={k: v for k, v in (("sequences", plan.sequences), ("frames", plan.frames))
                                     if v is not None}) for s in p.sets]
        p = p.model_copy(update={"sets": sets})
    return p


def run_cross_family(plan: CrossFamilyPlan, *, progress: bool = True,
                     log: Callable[[str], None] = print) -> CrossFamilyResults:
    """Data, models, evaluation (see the module docstring); one torch thread, the caller's count restored after."""
    with torch_threads(1):
        return _run_cross_family(plan, progress=progress, log=log)


def _run_cross_family(plan: CrossFamilyPlan, *, progress: bool, log: Callable[[str], None]) -> CrossFamilyResults:
    plan.commit = plan.commit or git_commit(Path(__file__).resolve().parent)
    protocol = resolved_protocol(plan)
    real = find_real_data(plan.shared_data)
    smoothers = ["none"] + [s for s in dict.fromkeys(plan.smoothers) if s != "none"]
    models = list(plan.models)
    labels = [m.label for m in models]
    if len(set(labels)) != len(labels) or (plan.trains and TRAINED in labels):
        raise InputError(f"model labels must differ (and '{TRAINED}' is the trained model's): {labels}",
                         field="--model")
    check_pipelines(models, smoothers)
    check_sets(protocol, real)
    t0 = time.perf_counter()
    records: dict[str, dict[str, Any]] = {m.label: {"refiner": m.refiner, "config": m.config, "trained": False}
                                          for m in models}
    if plan.trains:
        m, rec = train_refiner(plan, protocol, real, progress=progress, log=log)
        models.insert(0, m)
        records = {m.label: {"refiner": m.refiner, "config": m.config, "trained": True, "training": rec},
                   **records}
    t_train = time.perf_counter()
    if not models:
        log("no model given and --no-train: geometry only")
    sets: dict[str, SetResult] = {}
    skipped: dict[str, str] = {}
    refiners = ({g: ("none", {}) for g in GEOMETRIES}
                | {m.label: (m.refiner, dict(m.config)) for m in models})
    smoother_cfg = {s: (s, {}) for s in smoothers}
    for i, s in enumerate(protocol.sets):
        fam = {k: s.family(k) for k in KINDS}
        why = real.why_not(fam)
        if why:
            skipped[s.name] = why
            log(f"[{i + 1}/{len(protocol.sets)}] {s.name}: skipped: {why}")
            continue
        n, frames = protocol.size(s)
        path = plan.data_dir / _slug(s.name)
        extra = "" if s.jump_rate_per_min is None else f", {s.jump_rate_per_min:g} jumps per player-minute"
        extra += "" if s.proportion_sd is None else f", own proportions sd {s.proportion_sd:g}"
        log(f"[{i + 1}/{len(protocol.sets)}] {s.name}: {n} clips x {frames} frames "
            f"({', '.join(f'{k}={v}' for k, v in fam.items())}{extra})")
        cfg = protocol.synth_config(fam, frames, real, s.jump_rate_per_min, s.proportion_sd)
        reused = ensure_dataset(path, cfg, n, frames, s.seed, progress=progress, log=log)
        errors = player_frame_errors(path, refiners, smoother_cfg, initializers={GEOMETRY_FIT: "skeleton-fit"},
                                     progress=progress)
        sets[s.name] = SetResult(s, fam, protocol.held_out_in(s), path, reused, errors)
    t_eval = time.perf_counter()
    return CrossFamilyResults(plan, protocol, sets, skipped, records, smoothers, real,
                              {"train_s": t_train - t0, "evaluate_s": t_eval - t_train})
