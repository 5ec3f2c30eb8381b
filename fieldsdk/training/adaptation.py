"""``fieldsdk adapt``: fine-tune a trained refiner on a user's clips without ground truth.

The objective needs no labels (:mod:`fieldsdk.training.adaptation_losses`): reprojection
of the anchored skeleton through the calibrated, distorted camera, root speed and
acceleration within what players do, feet the pose shows at rest on the pitch and not
sliding, and agreement of overlapping windows. Guards against collapse:

* a **trust region** on the refined root vs the source model's (free within
  ``trust_radius_m``) and an **L2-SP** penalty toward the source weights;
* **early stopping** on a label-free criterion — the same objective, without the guards,
  on windows of held-out tracks (never trained on) — evaluated every ``eval_every``
  steps; the best evaluation wins, and that may be the source model itself (step 0);
* the **large-gain guard** (``guard="large-gain"``, default): the selected weights are kept
  only if, on the held-out tracks, the reprojection fell by at least ``min_data_gain`` or
  the root-motion term by ``min_motion_gain``; else the source weights are returned, with a
  message saying so (:func:`adoption_guard`);
* **refusal** (:class:`~fieldsdk.core.errors.InputError`, one line naming the clip) of
  a clip shorter than ``min_frames``, with fewer than ``min_player_frames`` player-frames
  the initializer answers, or whose observed 2D joints are under ``min_joint_share``.

The network runs in eval mode throughout (no dropout; a deterministic objective). The
adapted weights are an ordinary refiner weights file (:mod:`fieldsdk.refiners.weights`)
with an ``adaptation`` metadata entry: the source weights (path, SHA-256), the clips
(names, SHA-256 of their observations and cameras) and the settings.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from fieldsdk.core.data import Sequence
from fieldsdk.core.values import strict_values
from fieldsdk.core.threads import torch_threads
from fieldsdk.pipeline import Pipeline
from fieldsdk.refiners.box_convention import spec_with_setting
from fieldsdk.refiners.model import RefinerModel
from fieldsdk.refiners.weights import FORMAT, default_weights_path, file_digest, load_model, load_tensors, save_tensors
from fieldsdk.registry import get_registry
from fieldsdk.stages import follow_trained_settings
from fieldsdk.training import adaptation_losses as L
from fieldsdk.training.adaptation_data import (LABEL_FREE, AdaptConfig, AdaptData, check_clip, clip_digest,
                                               prepare_clips, sample_segments, segment_clip,
                                               segment_name, segment_starts)
from fieldsdk.training.losses import anchored_root
from fieldsdk.training.simulated_adaptation import SimulateConfig, adapt_by_simulation

__all__ = ["AdaptConfig", "AdaptData", "adapt", "adapt_refiner", "save_adapted", "load_sequences", "objective",
           "criterion", "label_free_terms", "adoption_guard", "prepare_clips", "check_clip", "read_adaptation"]

REPROJECTION_JOINTS = {"all": None, "hips": L.HIPS}


def objective(model: RefinerModel, b: dict[str, torch.Tensor], cfg: AdaptConfig, fps: float,
              scales: dict[str, float] | None = None,
              guards: bool = True) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The label-free objective of a window batch: weighted terms (+ the trust region when ``guards``).

    Each label-free term is divided by its ``scales`` entry (the source model's value on the
    held-out windows), so a weight of 1 means "as large as the source's".
    """
    ts = model.spec.target_stats
    pred = model.net(b["x"], b["in_mask"]).float()
    root = anchored_root(pred, b["init"], torch.tensor(ts.mean), torch.tensor(ts.std), model.spec.mode == "residual")
    m = b["in_mask"] & b["unique"]
    terms = {
        "reprojection": L.reprojection(root, b["pose3d"], b["kp2d"], b["jvalid"], b["K"], b["dist"], m,
                                       joints_used=REPROJECTION_JOINTS[cfg.reprojection_joints]),
        "smoothness": L.smoothness(L.to_world(root, b["R"], b["t"]), m, fps, cfg.v_max, cfg.a_max),
        "contact": L.contact(root, b["pose3d"], b["foot"], b["rest"], b["R"], b["t"], m),
        "consistency": L.window_consistency(root, b["flat"], m),
    }
    if cfg.box_ground > 0 or not guards:    # a training term only when weighted; always evaluated
        terms["box_ground"] = L.box_ground(root, b["ground"], b["gvalid"], b["R"], b["t"], m)
    if guards:
        terms["trust"] = L.trust_region(root, b["source_root"], m, cfg.trust_radius_m)
    sc = scales or {}
    total = sum(getattr(cfg, k) * v / sc.get(k, 1.0) for k, v in terms.items())
    return total, terms


@torch.no_grad()
def label_free_terms(model: RefinerModel, data: AdaptData, idx: np.ndarray, cfg: AdaptConfig,
                     batch_windows: int = 128) -> dict[str, float]:
    """Window-weighted mean of each label-free term over windows ``idx`` (in chunks of ``batch_windows``)."""
    tot: dict[str, float] = {k: 0.0 for k in LABEL_FREE}
    order = np.sort(idx)
    for i in range(0, len(order), batch_windows):
        part = order[i:i + batch_windows]
        _, terms = objective(model, data.batch(part), cfg, data.fps, guards=False)
        for k in LABEL_FREE:
            tot[k] += float(terms[k]) * len(part)
    return {k: v / max(len(order), 1) for k, v in tot.items()}


def criterion(terms: dict[str, float], scales: dict[str, float], cfg: AdaptConfig) -> float:
    """The label-free early-stopping criterion: ``criterion_weights`` of the source-normalised terms.

    The source model scores the sum of the weights.
    """
    w = cfg.criterion_weights
    return float(sum(w.get(k, 0.0) * terms[k] / scales[k] for k in LABEL_FREE))


def adoption_guard(source: dict, chosen: dict, cfg: AdaptConfig) -> tuple[bool, str]:
    """Whether to keep the chosen evaluation's weights, and why (the ``guard`` setting).

    The label-free terms can be lowered by moving the roots the wrong way when the 2D
    keypoints or the lifted poses are biased: on the simulator's held-out families the
    criterion fell while the true error rose, with the held-out data term (reprojection)
    falling by up to 11 % and the root-motion term (speed/acceleration beyond what players
    do) by up to 10.5 % (both at once on the hardest set). Where adaptation repaired a
    collapsed source, one of them fell by 15 % or more. The ``large-gain`` guard keeps
    adapted weights only where the data term fell by at least ``min_data_gain`` or the
    root-motion term by at least ``min_motion_gain``.
    """
    if chosen["step"] == 0:
        return False, "the source model scored best on the label-free criterion"

    def fall(k: str) -> float:       # relative fall; none where the source had nothing to lower
        return 1.0 - chosen[k] / source[k] if source[k] > 1e-9 else min(0.0, -chosen[k])

    data, motion = fall("reprojection"), fall("smoothness")
    moved = (f"the held-out data term (reprojection) changed by {-data:+.1%} and the root-motion term by "
             f"{-motion:+.1%} at step {chosen['step']}")
    if cfg.guard == "none":
        return True, f"guard off; {moved}"
    if data >= cfg.min_data_gain or motion >= cfg.min_motion_gain:
        return True, (f"{moved} (the guard needs a fall of {cfg.min_data_gain:.0%} of the data term or "
                      f"{cfg.min_motion_gain:.0%} of the motion term)")
    return False, (f"{moved}: neither fell by the {cfg.min_data_gain:.0%} / {cfg.min_motion_gain:.0%} the guard "
                   f"requires, and smaller falls came with a larger true error on biased simulator data")


def _chunks(windows: np.ndarray, tracks: np.ndarray, size: int) -> list[np.ndarray]:
    """Runs of up to ``size`` consecutive windows of one track (windows are ordered by track, then start)."""
    out = []
    for tr in np.unique(tracks[windows]):
        w = windows[tracks[windows] == tr]
        out += [w[i:i + size] for i in range(0, len(w), size)]
    return out


def adapt(model: RefinerModel, seqs: list[Sequence], cfg: AdaptConfig | None = None, *,
          initializer: str | None = None, initializer_config: dict | None = None, progress: bool = True,
          log: Callable[[str], None] = print,
          on_eval: Callable[[int, RefinerModel], dict] | None = None) -> tuple[RefinerModel, dict[str, Any]]:
    """Adapt a copy of ``model`` to ``seqs`` (no ground truth read); returns it and a summary.

    ``on_eval(step, model)`` is called at every criterion evaluation (studies use it to
    record the true error beside the label-free criterion); what it returns is kept in
    the history.
    """
    cfg = cfg or AdaptConfig()
    with torch_threads(cfg.threads):
        return _adapt(model, seqs, cfg, initializer=initializer, initializer_config=initializer_config,
                      progress=progress, log=log, on_eval=on_eval)


def _adapt(model: RefinerModel, seqs: list[Sequence], cfg: AdaptConfig, *, initializer: str | None,
           initializer_config: dict | None, progress: bool, log: Callable[[str], None],
           on_eval: Callable[[int, RefinerModel], dict] | None) -> tuple[RefinerModel, dict[str, Any]]:
    t0 = time.perf_counter()
    init_name = initializer or model.spec.initializer
    # settings left unset follow the ones the source was trained with, as in the Pipeline
    init_stage = get_registry().create("initializer", init_name, follow_trained_settings(
        init_name, initializer_config or {}, model.spec.initializer, model.spec.initializer_config))
    source = model
    model = RefinerModel(spec_with_setting(source.spec, cfg.box_convention), copy.deepcopy(source.net),
                         dict(source.metadata))
    model.net.eval()
    for s in seqs:    # refuse before any work
        if s.num_frames < cfg.min_frames:
            check_clip(s, np.zeros(s.observations.shape, bool), cfg)
    used = [part for s in seqs for part in sample_segments(s, cfg)]
    clips = [segment_clip(part.name) for part in used]
    cut = sorted({c for c in clips if c is not None})
    if cut:
        log(f"{len(cut)} clip(s) longer than max_frames={cfg.max_frames} ({', '.join(cut[:3])}"
            f"{', ...' if len(cut) > 3 else ''}): adapting on {sum(c is not None for c in clips)} evenly spaced "
            f"segments of {cfg.segment_frames} frames; --set max_frames=null adapts on every frame")
    data = prepare_clips(model, used, init_stage, cfg, progress)
    prep_s = time.perf_counter() - t0
    rng = np.random.default_rng(cfg.seed)
    n_tracks = int(data.track.max()) + 1
    held = rng.random(n_tracks) < cfg.holdout
    if held.all() or not held.any():
        held[:] = False
        held[rng.integers(n_tracks)] = n_tracks > 1
    tracks = data.track.numpy()
    all_w = np.arange(len(tracks))
    hold_w = all_w[held[tracks]]
    if len(hold_w) > cfg.max_holdout_windows:
        hold_w = rng.choice(hold_w, cfg.max_holdout_windows, replace=False)
    train_w = all_w[~held[tracks]]
    if len(hold_w) == 0:   # a single track: the criterion reads (a sample of) the training windows
        hold_w = train_w[:cfg.max_holdout_windows]
    chunks = _chunks(train_w, tracks, cfg.chunk)
    per_step = max(1, cfg.batch_size // cfg.chunk)
    src_params = [p.detach().clone() for p in model.net.parameters()]
    params = list(model.net.parameters())
    opt = torch.optim.Adam(params, lr=cfg.lr)
    torch.manual_seed(cfg.seed)

    ref = label_free_terms(model, data, hold_w, cfg)
    scales = {k: max(v, 1e-6) for k, v in ref.items()}

    def evaluate(step: int) -> dict:
        terms = label_free_terms(model, data, hold_w, cfg) if step else ref
        rec = {"step": step, "criterion": criterion(terms, scales, cfg), **terms}
        if on_eval is not None:
            rec.update(on_eval(step, model))
        return rec

    history = [evaluate(0)]
    best, best_step, best_state, bad = history[0]["criterion"], 0, copy.deepcopy(model.net.state_dict()), 0
    bar = tqdm(range(1, cfg.steps + 1), desc="adapting", disable=not progress, mininterval=1.0)
    sums: dict[str, float] = {}
    t_train = time.perf_counter()
    steps_run = 0
    for step in bar:
        pick = rng.choice(len(chunks), min(per_step, len(chunks)), replace=False)
        b = data.batch(np.concatenate([chunks[i] for i in pick]))
        loss, terms = objective(model, b, cfg, data.fps, scales)
        if cfg.l2sp > 0:
            terms["l2sp"] = L.l2_sp(params, src_params)
            loss = loss + cfg.l2sp * terms["l2sp"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        opt.step()
        steps_run = step
        for k, v in {"loss": loss, **terms}.items():
            v = float(v.detach()) if torch.is_tensor(v) else float(v)
            sums[k] = 0.9 * sums.get(k, v) + 0.1 * v
        bar.set_postfix({k[:5]: f"{v:.4f}" for k, v in sums.items()})
        if step % cfg.eval_every == 0 or step == cfg.steps:
            rec = evaluate(step)
            history.append(rec)
            if rec["criterion"] < best - 1e-6:
                best, best_step, best_state, bad = rec["criterion"], step, copy.deepcopy(model.net.state_dict()), 0
            else:
                bad += 1
            if bad >= cfg.patience and cfg.select == "criterion":
                log(f"early stopping at step {step}: criterion not better than {best:.5f} "
                    f"(step {best_step}) for {cfg.patience} evaluations")
                break
    bar.close()
    train_s = time.perf_counter() - t_train
    if cfg.select == "last":
        best, best_step = history[-1]["criterion"], history[-1]["step"]
    else:
        model.net.load_state_dict(best_state)
    chosen = next(r for r in history if r["step"] == best_step)
    adopted, reason = adoption_guard(history[0], chosen, cfg)
    if not adopted:                   # the source as it was: its weights and its spec (its box convention)
        model.net.load_state_dict(source.net.state_dict())
        model = RefinerModel(source.spec, model.net, dict(source.metadata))
    model.net.eval()
    summary = {"best_step": best_step, "criterion": best, "criterion_source": history[0]["criterion"],
               "adopted": adopted, "guard": reason,
               "steps_run": steps_run, "history": history, "prepare_s": prep_s, "train_s": train_s,
               "player_frames": int(data.arrays["in_mask"].sum()), "windows": int(len(tracks)),
               "held_out_windows": int(len(hold_w)), "initializer": init_name,
               "initializer_config": init_stage.config.model_dump(mode="json")}
    log(f"adapted on {len(seqs)} clips ({summary['player_frames']} player-frames): best step {best_step}, "
        f"criterion {history[0]['criterion']:.5f} -> {best:.5f} ({prep_s:.0f} s preparing, {train_s:.0f} s adapting)")
    log(f"adaptation adopted: {reason}" if adopted else
        f"adaptation NOT adopted: {reason}; the source weights are returned unchanged")
    return model, summary


def save_adapted(path: str | Path, model: RefinerModel, source_path: str | Path, seqs: list[Sequence],
                 cfg: AdaptConfig, summary: dict[str, Any]) -> Path:
    """Write adapted weights: an ordinary refiner file plus an ``adaptation`` metadata entry."""
    adaptation = {
        "method": "label-free",
        "source": {"path": str(source_path), "sha256": file_digest(source_path)},
        "clips": clip_records(seqs),
        "settings": cfg.model_dump(mode="json"), "initializer": summary["initializer"],
        "initializer_config": summary.get("initializer_config", {}),
        "best_step": summary["best_step"], "steps_run": summary["steps_run"],
        "adopted": summary["adopted"], "guard": summary["guard"],
        "criterion": {"source": summary["criterion_source"], "adapted": summary["criterion"]},
        "history": summary["history"],
    }
    return write_adapted(path, model, adaptation)


def write_adapted(path: str | Path, model: RefinerModel, adaptation: dict[str, Any]) -> Path:
    """An ordinary refiner weights file with an ``adaptation`` metadata entry (written atomically)."""
    tensors = {k: v.float() if v.is_floating_point() else v for k, v in model.net.state_dict().items()}
    meta = {"format": FORMAT, "spec": model.spec.model_dump(mode="json"),
            "training": model.metadata.get("training", {}), "metrics": model.metadata.get("metrics", {}),
            "adaptation": adaptation}
    return save_tensors(path, tensors, meta)


def clip_records(seqs: list[Sequence]) -> list[dict[str, Any]]:
    """Names and SHA-256 digests of the clips adapted on (for the weights' metadata)."""
    return [{"name": s.name, "source": str(s.source) if s.source else None, "sha256": clip_digest(s)} for s in seqs]


def load_sequences(data: str | Path, sequences: list[str] | None = None,
                   config: AdaptConfig | None = None) -> list[Sequence]:
    """Every clip (or the named ones) at ``data``: a video.json file or a FIFA-layout directory.

    With ``config.max_frames``, a clip longer than that whose source reads frame ranges (the
    FIFA layout, memory-mapped) is read only where its segments lie
    (:func:`~fieldsdk.training.adaptation_data.sample_segments`' segments, named
    ``clip@start``): a whole match is never held in memory for the few percent adapted on.
    """
    pipe = Pipeline(refiner="none")
    opened = pipe.open(data)
    out = []
    for name in pipe.select(opened, sequences):
        starts = None
        if config is not None and hasattr(opened.source, "read_frames"):
            starts = segment_starts(opened.source.num_frames(opened.path, name), config)
        if starts is None:
            out.append(pipe.load(opened, name))
            continue
        for a in starts:
            with strict_values(pipe.strict):
                seq = opened.source.read_frames(opened.path, name, slice(int(a), int(a) + config.segment_frames))
            out.append(pipe.load(seq.model_copy(update={"name": segment_name(name, int(a))})))
    return out


def adapt_refiner(data: str | Path, out: str | Path, *, refiner: str = "tcn", weights: str | Path | None = None,
                  initializer: str | None = None, config: AdaptConfig | SimulateConfig | None = None,
                  sequences: list[str] | None = None, progress: bool = True,
                  log: Callable[[str], None] = print) -> dict[str, Any]:
    """Adapt ``refiner`` (its ``weights``, default the shipped ones) to the clips at ``data``; write ``out``.

    ``initializer``: unset, the one the weights were trained after. ``config``: an
    :class:`AdaptConfig` (label-free losses, the default) or a
    :class:`~fieldsdk.training.simulated_adaptation.SimulateConfig` (adapt by simulating
    clips matched to these ones, :mod:`fieldsdk.training.simulated_adaptation`).
    """
    cfg = config or AdaptConfig()
    src = Path(weights) if weights is not None else default_weights_path(refiner)
    model = load_model(src, arch=refiner)
    initializer = initializer or model.spec.initializer      # unset: the one the weights were trained after
    if isinstance(cfg, SimulateConfig):
        seqs = load_sequences(data, sequences, AdaptConfig())
        estimate = None
        if cfg.motion != "simulator":           # only the clips' own motion reads the source pipeline's estimate
            pipe = Pipeline(initializer=initializer, refiner=refiner, refiner_config={"weights": str(src)})
            estimate = lambda s: pipe.process(s).joints_world
        adapted, summary = adapt_by_simulation(model, seqs, cfg, initializer=initializer, progress=progress, log=log,
                                               estimate=estimate)
        write_adapted(out, adapted, {
            "method": "simulate", "source": {"path": str(src), "sha256": file_digest(src)},
            "clips": clip_records(seqs), "settings": cfg.model_dump(mode="json"),
            **{k: v for k, v in summary.items() if k != "method"}})
    else:
        seqs = load_sequences(data, sequences, cfg)
        adapted, summary = adapt(model, seqs, cfg, initializer=initializer, progress=progress, log=log)
        save_adapted(out, adapted, src, seqs, cfg, summary)
    summary["out"] = str(out)
    summary["source"] = str(src)
    return summary


def read_adaptation(path: str | Path) -> dict[str, Any] | None:
    """The ``adaptation`` metadata of a weights file (None for weights that were not adapted)."""
    _, meta = load_tensors(path)
    return meta.get("adaptation")
