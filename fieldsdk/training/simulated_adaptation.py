"""``fieldsdk adapt --method simulate``: adapt a refiner by simulating clips that look like the user's.

The user's clips have no ground truth, but the simulator has, for any observation model it
can draw. So instead of label-free losses (:mod:`fieldsdk.training.adaptation`, whose terms
fell while the true error rose on the held-out families of docs/adaptation.md), this method

1. **measures** the user's clips with label-free statistics of their observations
   (:mod:`fieldsdk.training.observation_stats`: how the 2D keypoints move against the body
   at several lags, the lifter's body proportions and smoothness, the boxes against the
   keypoints);
2. **matches** the simulator's observation model to them: for each kind of upstream output
   (2D keypoints, relative 3D pose, boxes) the family and strength whose simulated clips,
   seen through the user's own cameras, give the nearest statistics — every family the
   simulator has, including those the shipped refiners were never trained on — and the
   spread of the players' own body proportions (``proportion_sds``: real players' differ,
   the simulator's default players share one body), by coordinate descent over the kinds
   (``rounds``);
3. **simulates** labelled clips with that observation model on the user's cameras and
   **fine-tunes** the refiner on them with the ordinary supervised objective, early-stopped
   on matched simulated validation clips; the result is kept only if it lowered that
   validation error by ``min_gain`` (else the source weights are returned, with a message).

**Guard**: a kind whose nearest simulated model lies more than ``max_distance`` (2) standard
errors away (root mean square over its statistics) means the simulator cannot reproduce the
clips; then nothing is fine-tuned and the source weights are returned with a message. (On the
held-out ``blind`` model, adapting to the nearest families regardless made the TCN worse,
docs/adaptation.md; this guard was added after that measurement.)

It adapts to what the simulator can express: an observation model of another form is only
approximated by the nearest family (docs/adaptation.md measures it on the held-out ``blind``
model, written without reading the families).
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from tqdm.auto import tqdm

from fieldsdk.core.data import Sequence
from fieldsdk.core.errors import InputError
from fieldsdk.refiners.box_convention import BoxConventionSetting, spec_with_setting
from fieldsdk.refiners.model import RefinerModel
from fieldsdk.refiners.windows import WINDOW
from fieldsdk.stages import follow_trained_settings
from fieldsdk.synth.cameras import RealCamera, real_rig
from fieldsdk.synth.config import MAX_FRAMES, NoiseConfig, SynthConfig
from fieldsdk.synth.families import BOX_CONVENTIONS, FAMILIES_2D, FAMILIES_3D
from fieldsdk.synth.scene import simulate
from fieldsdk.training.config import LossConfig
from fieldsdk.training.dataset import build_split
from fieldsdk.training.losses import refiner_loss
from fieldsdk.training.observation_stats import GROUPS, statistics_with_errors
from fieldsdk.training.resimulation import estimated_motion, resimulate
from fieldsdk.training.trainer import evaluate_split

#: the kinds matched and the simulator's families of each (held-out ones included)
#: and, as a kind of its own, the players' bodies: "own-proportions" at a strength that is the sd of
#: each player's own limb lengths (``players.proportion_sd``), candidates ``proportion_sds``
BODY = "body"
KIND_FAMILIES: dict[str, tuple[str, ...]] = {"family2d": FAMILIES_2D, "family3d": FAMILIES_3D, "box": BOX_CONVENTIONS,
                                             BODY: ("own-proportions",)}
POOL_FIELD = {"family2d": ("pool2d", "strength2d"), "family3d": ("pool3d", "strength3d"),
              "box": ("pool_box", "strength_box")}
KIND_LABELS = {"family2d": "2D keypoints", "family3d": "relative 3D pose", "box": "boxes",
               BODY: "players' body proportions"}
DEFAULT_MATCH = {"family2d": ("independent", 1.0), "family3d": ("orient-scale", 1.0), "box": ("tight", 1.0),
                 BODY: ("own-proportions", 0.0)}
#: the statistics each kind is matched on: the body by the lifter's proportions and their spread
MATCH_GROUPS: dict[str, tuple[str, ...]] = {**GROUPS, BODY: ("p3_leg_torso", "p3_leg_torso_sd", "p3_arm_torso_sd",
                                                            "p3_leg_cv")}


#: what helps where the simulator cannot reproduce the clips, per architecture: a fine-tune with labels
#: of the shipped weights (docs/adaptation.md, "The blind models' gap")
LABELLED_HINT = {"tcn": (
    "With ground truth for some clips of this kind, a fine-tune with labels can do what this cannot: "
    "fieldsdk train LABELLED --config tcn_finetune --set init_weights=tcn --set features.pitch=false --out DIR "
    "(docs/adaptation.md: ten minutes of it took the TCN from 10.6-12.0 to 6.1-7.5 cm on observation models "
    "the simulator cannot reproduce)")}


class SimulateConfig(BaseModel):
    """Settings of ``fieldsdk adapt --method simulate`` (``--set KEY=VALUE``)."""

    # every number finite (no NaN, no infinity)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    box_convention: BoxConventionSetting = Field("match", description=(
        "the boxes fine-tuned on, as the refiners' option of that name feeds them at inference (match, its "
        "default: every simulated clip's boxes mapped toward the training convention; auto: as the source "
        "weights were trained); recorded in the weights' features.box_convention"))
    strengths: list[Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)]] = Field(
        [0.6, 1.0, 1.6, 2.2], min_length=1, description=(
            "strength factors tried for each family (factors on its error magnitudes, > 0: at 0 every family of a "
            "kind would be the same exact observations)"))
    proportion_sds: list[Annotated[float, Field(ge=0, le=0.2, allow_inf_nan=False)]] = Field(
        [0.0, 0.03], min_length=1, description=(
            "candidate sds of the simulated players' own leg, arm and trunk lengths (players.proportion_sd), "
            "matched like a kind; 0: every player the simulator's one body"))
    rounds: int = Field(2, ge=1, description="coordinate-descent rounds over the kinds")
    reference_clips: int = Field(3, ge=2, description="simulated clips per candidate observation model")
    reference_frames: int = Field(500, ge=50, le=MAX_FRAMES, description="frames of each reference clip (at most the clips')")
    relative_floor: float = Field(0.03, ge=0, description=(
        "a statistic's scale is at least this share of its value (its standard error when larger)"))
    train_clips: int = Field(12, ge=1, description="matched clips to fine-tune on")
    val_clips: int = Field(3, ge=1, description="matched clips to early-stop on")
    frames: int = Field(500, ge=50, le=MAX_FRAMES, description="frames of each matched clip")
    strength_spread: float = Field(1.25, ge=1.0, le=10, description=(
        "the matched clips draw each kind's strength in [s / spread, s * spread] around the matched s"))
    minutes: float = Field(10.0, gt=0, description="fine-tuning wall-clock budget")
    max_steps: int | None = Field(None, ge=1, description="stop after this many steps (unset: the time budget)")
    lr: float = Field(1e-4, gt=0)
    weight_decay: float = Field(3.2e-4, ge=0)
    batch_size: int = Field(64, ge=1)
    eval_every: int = Field(100, ge=1, description="steps between validations")
    min_gain: float = Field(0.02, ge=0, description=(
        "keep the fine-tuned weights only if the matched validation error fell by this share"))
    max_distance: float | None = Field(2.0, gt=0, description=(
        "adapt only if every kind's match lies within this distance (root mean square of the statistics' "
        "differences in standard errors); farther, the simulator cannot reproduce these clips and the "
        "source weights are kept (null: adapt regardless)"))
    min_player_frames: int = Field(500, ge=1, description="refuse clips with fewer observed player-frames")
    min_frames: int = Field(WINDOW, ge=2, description=(
        "refuse a clip shorter than this (one window: the statistics and the fine-tune read windows)"))
    motion: Literal["simulator", "clips", "both"] = Field("simulator", description=(
        "the motion of the clips fine-tuned on: simulator (the simulator's play on the clips' camera rigs), "
        "clips (the clips' own players as the source pipeline places them, re-simulated through the clips' own "
        "cameras: fieldsdk.training.resimulation) or both (half each)"))
    seed: int = 0


def user_rigs(seqs: list[Sequence]):
    """A camera rig per clip from its calibration (centre, intrinsics and zoom kept; the simulator aims it)."""
    rigs = []
    for s in seqs:
        c = s.cameras
        cam = RealCamera(path=Path(s.name), K=np.asarray(c.K, float), dist=np.asarray(c.dist, float)[:, :2],
                         R0=np.asarray(c.R[0], float), t0=np.asarray(c.t[0], float))
        rigs.append(real_rig(cam, name=s.name))
    return rigs


def noise_config(match: dict[str, tuple[str, float]], spread: float = 1.0) -> NoiseConfig:
    """The simulator's observation model for one family and strength per kind."""
    upd: dict[str, Any] = {}
    for kind, (family, strength) in match.items():
        if kind not in POOL_FIELD:           # the body is not an observation model
            continue
        pool, field = POOL_FIELD[kind]
        upd.update({kind: "randomise", pool: [family], field: (strength / spread, strength * spread)})
    return NoiseConfig(**upd)


def _simulated(seqs: list[Sequence], match, n: int, frames: int, seed: int, spread: float = 1.0) -> list[Sequence]:
    rigs = user_rigs(seqs)
    W, H = seqs[0].cameras.image_size
    base = SynthConfig(frames=frames, noise=noise_config(match, spread))
    base.camera.image_size = (int(W), int(H))
    base.players.proportion_sd = match.get(BODY, DEFAULT_MATCH[BODY])[1]
    return [simulate(base, seed=seed + i, name=f"matched-{seed + i}", rig=rigs[i % len(rigs)]).sequence
            for i in range(n)]


def _resimulated(seqs: list[Sequence], motions, match, n: int, seed: int, spread: float) -> list[Sequence]:
    noise = noise_config(match, spread)
    out = []
    for i in range(n):
        seq, motion = seqs[i % len(seqs)], motions[i % len(seqs)]
        out.append(resimulate(seq, *motion, noise, seed + i, name=f"resimulated-{seq.name}-{seed + i}"))
    return out


def _scales(target: dict, target_err: dict, ref_err: dict, keys: list[str], rel_floor: float) -> np.ndarray:
    """Each statistic's scale: the standard errors of the clips' value and the candidate's, combined,
    at least ``rel_floor`` of the value (a single clip has no spread to estimate its error from)."""
    out = []
    for k in keys:
        se = np.hypot(np.nan_to_num(target_err[k]), np.nan_to_num(ref_err[k]))
        out.append(max(se, rel_floor * abs(target[k]), 1e-3))
    return np.array(out)


def match_observation_model(seqs: list[Sequence], cfg: SimulateConfig, *, progress: bool = True,
                            log: Callable[[str], None] = print) -> dict[str, Any]:
    """The family and strength per kind whose simulated clips' statistics are nearest the clips'.

    Distance: the root mean square of each statistic's difference in units of its standard
    error (:func:`_scales`), over the statistics of that kind (:data:`MATCH_GROUPS`).
    """
    target, target_err = statistics_with_errors(seqs)
    frames = min(cfg.reference_frames, min(s.num_frames for s in seqs))
    cache: dict[tuple, tuple[dict[str, float], dict[str, float]]] = {}
    match = dict(DEFAULT_MATCH)
    def strengths(kind: str) -> list[float]:
        return cfg.proportion_sds if kind == BODY else cfg.strengths

    n_eval = cfg.rounds * sum(len(f) * len(strengths(k)) for k, f in KIND_FAMILIES.items())
    bar = tqdm(total=n_eval, desc="matching the observation model", unit="model", disable=not progress, leave=False)
    distances: dict[str, dict[str, float]] = {}
    for _ in range(cfg.rounds):
        for kind, families in KIND_FAMILIES.items():
            cands = [(f, s) for f in families for s in strengths(kind)]
            d = []
            for cand in cands:
                m = {**match, kind: cand}
                key = tuple(sorted(m.items()))
                if key not in cache:
                    cache[key] = statistics_with_errors(
                        _simulated(seqs, m, cfg.reference_clips, frames, cfg.seed + 10_000))
                ref, ref_err = cache[key]
                keys = [k for k in MATCH_GROUPS[kind] if np.isfinite(target[k]) and np.isfinite(ref[k])]
                if not keys:
                    raise InputError(f"no statistic of the {kind} observations could be measured on these clips")
                z = (np.array([ref[k] for k in keys]) - np.array([target[k] for k in keys])) / \
                    _scales(target, target_err, ref_err, keys, cfg.relative_floor)
                d.append(float(np.sqrt(np.mean(z ** 2))))
                bar.update()
            match[kind] = cands[int(np.argmin(d))]
            distances[kind] = {f"{f}@{s:g}": round(x, 3) for (f, s), x in zip(cands, d)}
    bar.close()
    final = cache[tuple(sorted(match.items()))][0]
    log("matched observation model: " + ", ".join(
        f"{k} {f} sd {s:g}" if k == BODY else f"{k} {f} x{s:g}" for k, (f, s) in match.items()) +
        " (distance " + ", ".join(f"{distances[k][f'{f}@{s:g}']:.2f}" for k, (f, s) in match.items()) + ")")
    return {"match": {k: {"family": f, "strength": s} for k, (f, s) in match.items()},
            "statistics": target, "matched_statistics": final, "distances": distances}


def initializer_settings(model: RefinerModel, initializer: str) -> dict[str, Any]:
    """The settings ``initializer`` runs with under ``model``: the ones its weights were trained after."""
    s = model.spec
    return follow_trained_settings(initializer, {}, s.initializer, s.initializer_config)


def finetune(model: RefinerModel, train_seqs: list[Sequence], val_seqs: list[Sequence], cfg: SimulateConfig, *,
             initializer: str = "ray-ground", progress: bool = True, name: str = "matched",
             log: Callable[[str], None] = print) -> tuple[RefinerModel, dict[str, Any]]:
    """Supervised fine-tuning of ``model`` (its feature and target statistics kept), best on ``val_seqs``
    (``name``: what the clips are, in the progress bars)."""
    s = model.spec
    kw = dict(initializer=initializer, initializer_config=initializer_settings(model, initializer),
              features=s.features, mode=s.mode, window=s.window, stride=s.stride,
              feature_stats=s.feature_stats, target_stats=s.target_stats)
    train, _, _ = build_split(train_seqs, name=f"{name} train", progress=progress, **kw)
    val, _, _ = build_split(val_seqs, name=f"{name} val", progress=progress, **kw)
    if len(train) == 0 or len(val) == 0:
        raise InputError(f"the {name} clips gave no training windows (too few frames or players)")
    model = copy.deepcopy(model)
    mean, std = torch.tensor(s.target_stats.mean), torch.tensor(s.target_stats.std)
    opt = torch.optim.AdamW(model.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    source = best = evaluate_split(model, val)["root_error_cm"]
    best_state, best_step, history = copy.deepcopy(model.net.state_dict()), 0, [(0, source)]
    rng = np.random.default_rng(cfg.seed)
    t0, step = time.perf_counter(), 0
    limit = cfg.max_steps or 10 ** 9
    bar = tqdm(total=cfg.max_steps, desc=f"fine-tuning on {name} clips", unit="step", disable=not progress, leave=False)
    while step < limit and time.perf_counter() - t0 < 60 * cfg.minutes:
        model.net.train()
        batch = train.batch(rng.integers(0, len(train), cfg.batch_size))
        loss, _ = refiner_loss(model.net(batch["x"], batch["in_mask"]).float(), batch, mean, std, LossConfig(),
                               s.mode == "residual")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.net.parameters(), 1.0)
        opt.step()
        step += 1
        bar.update()
        if step % cfg.eval_every == 0:
            e = evaluate_split(model, val)["root_error_cm"]
            history.append((step, e))
            bar.set_postfix(loss=f"{loss.item():.3f}", val_cm=f"{e:.2f}", best=f"{min(best, e):.2f}")
            if e < best:
                best, best_state, best_step = e, copy.deepcopy(model.net.state_dict()), step
    bar.close()
    model.net.load_state_dict(best_state)
    model.net.eval()
    return model, {"val_source_cm": source, "val_best_cm": best, "best_step": best_step, "steps_run": step,
                   "seconds": time.perf_counter() - t0, "history": history,
                   "train_windows": len(train), "val_windows": len(val)}


def adapt_by_simulation(model: RefinerModel, seqs: list[Sequence], cfg: SimulateConfig | None = None, *,
                        initializer: str = "ray-ground", progress: bool = True,
                        log: Callable[[str], None] = print,
                        estimate: Callable[[Sequence], np.ndarray] | None = None) -> tuple[RefinerModel, dict[str, Any]]:
    """Match, simulate, fine-tune (see the module docstring). Returns the model to keep and a summary.

    ``estimate``: a clip's world joints ``(T, N, 25, 3)`` as the source pipeline places them (NaN where
    invalid); needed by ``cfg.motion`` ``clips`` and ``both``."""
    cfg = cfg or SimulateConfig()
    if not seqs:
        raise InputError("no clips to adapt on")
    for s in seqs:
        if s.num_frames < cfg.min_frames:
            raise InputError(f"clip has {s.num_frames} frames; adapting by simulation needs at least "
                             f"{cfg.min_frames} (one window)", file=s.name)
        n = int(np.asarray(s.observations.present).sum())
        if n < cfg.min_player_frames:
            raise InputError(f"only {n} player-frames are observed; adapting by simulation needs at least "
                             f"{cfg.min_player_frames} to measure the observations", file=s.name)
    t0 = time.perf_counter()
    init_config = initializer_settings(model, initializer)
    matched = match_observation_model(seqs, cfg, progress=progress, log=log)
    match = {k: (v["family"], v["strength"]) for k, v in matched["match"].items()}
    dist = {k: matched["distances"][k][f"{f}@{s:g}"] for k, (f, s) in match.items()}
    matched["match_distance"] = dist
    far = {k: d for k, d in dist.items() if cfg.max_distance is not None and d > cfg.max_distance}
    if far:
        guard = ("no simulated observation model reproduces these clips: the nearest lies "
                 + ", ".join(f"{d:.2f}" for d in far.values()) + " standard errors away for the "
                 + ", ".join(KIND_LABELS[k] for k in far) + f" (at most {cfg.max_distance:g})")
        if len(seqs) > cfg.reference_clips:
            # measured (docs/adaptation.md): 20 clips on 20 rigs against references on the first 3 clips'
            # cameras lay 3.1 standard errors off in 2D; with 8 reference clips 0.2
            guard += (f"; the reference clips were simulated on the cameras of {cfg.reference_clips} of these "
                      f"{len(seqs)} clips (--set reference_clips={min(len(seqs), 8)} simulates on more)")
        log(f"source weights kept: {guard}; fine-tuning on a model that does not match could make it worse "
            "(--set max_distance=null adapts regardless)"
            + (f". {LABELLED_HINT[model.spec.arch]}" if model.spec.arch in LABELLED_HINT else ""))
        return model, {"method": "simulate", "initializer": initializer, "initializer_config": init_config,
                       "adopted": False, "guard": guard,
                       **matched, "steps_run": 0, "best_step": 0, "history": [],
                       "simulate_seconds": time.perf_counter() - t0}
    # fine-tune on the boxes inference will feed: mapped as the refiners' box_convention option maps them
    source = model
    model = RefinerModel(spec_with_setting(model.spec, cfg.box_convention), model.net, dict(model.metadata))
    if cfg.motion == "simulator":
        train = _simulated(seqs, match, cfg.train_clips, cfg.frames, cfg.seed, cfg.strength_spread)
        val = _simulated(seqs, match, cfg.val_clips, cfg.frames, cfg.seed + 5_000, cfg.strength_spread)
    else:
        if estimate is None:
            raise InputError("motion 'clips' re-simulates the source pipeline's estimate of the clips: "
                             "pass estimate= (a function from a clip to its world joints)", field="motion")
        motions = [estimated_motion(estimate(s), float(s.fps)) for s in seqs]
        n_own = cfg.train_clips if cfg.motion == "clips" else (cfg.train_clips + 1) // 2
        v_own = cfg.val_clips if cfg.motion == "clips" else (cfg.val_clips + 1) // 2
        train = _resimulated(seqs, motions, match, n_own, cfg.seed, cfg.strength_spread)
        val = _resimulated(seqs, motions, match, v_own, cfg.seed + 5_000, cfg.strength_spread)
        if cfg.motion == "both":
            train += _simulated(seqs, match, cfg.train_clips - n_own, cfg.frames, cfg.seed, cfg.strength_spread)
            val += _simulated(seqs, match, cfg.val_clips - v_own, cfg.frames, cfg.seed + 5_000, cfg.strength_spread)
    t_sim = time.perf_counter() - t0
    tuned, ft = finetune(model, train, val, cfg, initializer=initializer, progress=progress, log=log)
    gain = 1.0 - ft["val_best_cm"] / ft["val_source_cm"] if ft["val_source_cm"] > 0 else 0.0
    adopted = ft["best_step"] > 0 and gain >= cfg.min_gain
    guard = (f"matched validation error {ft['val_source_cm']:.2f} -> {ft['val_best_cm']:.2f} cm "
             f"({-100 * gain:+.1f} %, step {ft['best_step']} of {ft['steps_run']})")
    if adopted:
        log(f"adopted: {guard}")
    elif ft["best_step"] == 0:
        log(f"source weights kept: {guard}; the source scored best on the matched validation clips")
    else:
        log(f"source weights kept: {guard}; a fall of at least {100 * cfg.min_gain:g} % is needed")
    summary = {"method": "simulate", "initializer": initializer, "initializer_config": init_config,
               "adopted": adopted, "guard": guard,
               **matched, **ft, "simulate_seconds": t_sim}
    return (tuned if adopted else source), summary
