"""Self-supervised adaptation (``fieldsdk adapt``) before vs after, on a held-out simulator condition.

Splits the clips of DATA (a FIFA-layout directory with ``joints_3d_gt/``, e.g. from
``fieldsdk synth`` with observation-noise settings changed away from the training defaults)
by camera rig into an *adapt* half and an *other* half; adapts the source refiner on the
adapt half **without reading its ground truth**; then reports the root error before and
after on (a) the clips it adapted on and (b) the other clips, with paired sequence-cluster
bootstrap intervals, the gap closed toward an in-condition-trained model (``--incond``),
and the correlation of the label-free early-stopping criterion with the true error over
the adaptation steps (ground truth used only here, held back from the adaptation).

    .venv/bin/python benchmarks/bench_adapt.py DATA [--incond runs/incond/model.safetensors]
        [--set steps=300] [--json out.json]

All numbers are on simulator data (``fieldsdk synth``), not real footage.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fieldsdk.core.joints import root_of
from fieldsdk.evaluation.intervals import cluster_bootstrap_mean, paired_difference
from fieldsdk.io.fifa import read_sequence, sequence_names
from fieldsdk.refiners.features import FeatureConfig, sequence_features
from fieldsdk.refiners.weights import default_weights_path, load_model
from fieldsdk.refiners.windows import overlap_average
from fieldsdk.registry import get_registry
from fieldsdk.training.adaptation import LABEL_FREE, AdaptConfig, adapt, save_adapted
from fieldsdk.training.init_weights import feature_columns


class Evaluator:
    """Cached initial roots, raw features and windows of clips with ground truth: root errors of any model."""

    def __init__(self, seqs, initializer: str = "ray-ground"):
        init_stage = get_registry().create("initializer", initializer, {})
        self.items = []
        for s in seqs:
            init = init_stage.initialize(s)
            raw = sequence_features(s, None, init.extras.get("ground_cam"))
            gt = root_of(s.joints_world_gt)
            self.items.append((s, init, raw, gt))

    @torch.no_grad()
    def errors(self, model=None) -> tuple[np.ndarray, np.ndarray]:
        """Per player-frame root error (m) over every clip (NaN where no answer/GT) and the clip labels."""
        vals, labels = [], []
        for s, init, raw, gt in self.items:
            root = init.root_cam.copy()
            if model is not None:
                # the cache holds every group; a model sees its own (e.g. no pitch landmarks)
                x = model.spec.feature_stats.apply(raw[..., feature_columns(FeatureConfig(), model.spec.features)])
                win, _ = model.windows(init.valid)
                wm = init.valid[win.frames, win.player[:, None]]
                y = model.predict_windows(torch.from_numpy(x[win.frames, win.player[:, None]]),
                                          torch.from_numpy(wm)).numpy()
                d = model.denormalise(overlap_average(y, win, wm & win.unique, init.valid.shape))
                root = root + d if model.spec.mode == "residual" else d
            c = s.cameras
            rw = np.einsum("tji,tnj->tni", c.R, root - c.t[:, None])
            e = np.linalg.norm(rw - gt, axis=-1)
            e[~init.valid] = np.nan
            vals.append(e.ravel())
            labels.append(np.full(e.size, s.name))
        return np.concatenate(vals), np.concatenate(labels)


def _parse_set(values):
    out = {}
    for v in values:
        k, _, raw = v.partition("=")
        try:
            out[k] = json.loads(raw)
        except json.JSONDecodeError:
            out[k] = raw
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--weights", type=Path, default=default_weights_path("tcn"), help="source weights")
    ap.add_argument("--incond", action="append", default=[],
                    help="a model trained in-condition (for the gap closed); repeatable, LABEL=PATH or PATH")
    ap.add_argument("--save", type=Path, help="also write the adapted weights here")
    ap.add_argument("--adapted", type=Path, help="evaluate these adapted weights instead of adapting (no trajectory)")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="AdaptConfig field=value")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--trajectory-frames", type=int, default=150,
                    help="frames per clip for the true-error trajectory over the adaptation steps")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    names = sequence_names(args.data)
    seqs = [read_sequence(args.data, n) for n in names]
    rigs = sorted({n.rsplit("-", 1)[0] for n in names})
    adapt_rigs = set(rigs[: len(rigs) // 2])
    A = [s for s in seqs if s.name.rsplit("-", 1)[0] in adapt_rigs]
    B = [s for s in seqs if s.name.rsplit("-", 1)[0] not in adapt_rigs]
    print(f"simulator data: {args.data}: adapt on {len(A)} clips ({', '.join(sorted(adapt_rigs))}), "
          f"other {len(B)} clips")
    evA, evB = Evaluator(A), Evaluator(B)
    source = load_model(args.weights)
    before = {"A": evA.errors(source), "B": evB.errors(source)}
    geometry = {"A": evA.errors(None), "B": evB.errors(None)}

    # the trajectory over the steps on the first --trajectory-frames frames of every clip (cheaper)
    tA = Evaluator([s.slice(slice(0, args.trajectory_frames)) for s in A])
    tB = Evaluator([s.slice(slice(0, args.trajectory_frames)) for s in B])

    def on_eval(step, model):
        ea, eb = tA.errors(model)[0], tB.errors(model)[0]
        return {"true_A_cm": float(np.nanmean(ea) * 100), "true_B_cm": float(np.nanmean(eb) * 100)}

    cfg = AdaptConfig.model_validate(_parse_set(args.sets))
    unlabeled = [s.model_copy(update={"joints_world_gt": None}) for s in A]   # adaptation never sees GT
    t0 = time.perf_counter()
    if args.adapted:
        adapted, summary = load_model(args.adapted), {"history": []}
    else:
        adapted, summary = adapt(source, unlabeled, cfg, on_eval=on_eval)
    wall = time.perf_counter() - t0
    after = {"A": evA.errors(adapted), "B": evB.errors(adapted)}
    if args.save and not args.adapted:
        save_adapted(args.save, adapted, args.weights, unlabeled, cfg, summary)
    refs = {}
    for spec in args.incond:
        label, _, path = spec.rpartition("=")
        m = load_model(path)
        refs[label or Path(path).stem] = {"A": evA.errors(m), "B": evB.errors(m)}
    rows = {}
    print(f"\n{'clips':28} {'geometry':>10} {'before':>22} {'after':>22} {'after - before (paired)':>26}")
    for key, label in (("A", "(a) adapted-on clips"), ("B", "(b) other clips, same cond.")):
        e0, lab = before[key]
        e1, _ = after[key]
        g, _ = geometry[key]
        ib = cluster_bootstrap_mean(e0 * 100, lab)
        ia = cluster_bootstrap_mean(e1 * 100, lab)
        d = paired_difference(e0 * 100, e1 * 100, lab)
        row = {"geometry_cm": float(np.nanmean(g) * 100), "before": ib.as_dict(), "after": ia.as_dict(),
               "after_minus_before": d.as_dict(), "player_frames": int(np.isfinite(e0).sum())}
        line = (f"{label:28} {row['geometry_cm']:>8.1f}cm {ib.format(1, 'cm'):>22} {ia.format(1, 'cm'):>22} "
                f"{d.format(2, 'cm'):>26}")
        for name, ref in refs.items():
            ei = ref[key][0]
            ic = float(np.nanmean(ei) * 100)
            gap = (ib.estimate - ia.estimate) / (ib.estimate - ic) if ib.estimate != ic else float("nan")
            row.setdefault("in_condition", {})[name] = {
                "root_error_cm": ic, "gap_closed": gap,
                "minus_before": paired_difference(e0 * 100, ei * 100, lab).as_dict(),
                "after_minus_it": paired_difference(ei * 100, e1 * 100, lab).as_dict()}
            line += (f"\n    in-condition '{name}': {ic:.1f} cm (vs before "
                     f"{paired_difference(e0 * 100, ei * 100, lab).format(2, 'cm')}); adaptation closes {gap:.0%} of the gap")
        rows[key] = row
        print(line)
    h = summary["history"]
    crit = np.array([r["criterion"] for r in h])
    true = np.array([r["true_A_cm"] for r in h])
    corr = {}
    rank = lambda v: np.argsort(np.argsort(v))   # noqa: E731
    if len(h) > 2 and crit.std() > 0 and true.std() > 0:
        corr = {"pearson": float(np.corrcoef(crit, true)[0, 1]),
                "spearman": float(np.corrcoef(rank(crit), rank(true))[0, 1]), "points": len(h)}
    signals = ["criterion", *LABEL_FREE]
    per_term = {}
    if len(h) > 2 and true.std() > 0:
        for k in signals:
            v = np.array([r[k] for r in h])
            if v.std() > 0:
                per_term[k] = {"pearson": float(np.corrcoef(v, true)[0, 1]),
                               "spearman": float(np.corrcoef(rank(v), rank(true))[0, 1])}
    print(f"\nstep  {'  '.join(f'{k[:10]:>10}' for k in signals)}  true root error A / B (cm, first "
          f"{args.trajectory_frames} frames of each clip)")
    for r in h:
        print(f"{r['step']:>4}  {'  '.join(f'{r[k]:>10.5f}' for k in signals)}  "
              f"{r['true_A_cm']:.2f} / {r['true_B_cm']:.2f}")
    print(f"criterion vs true error on the adapted clips: {corr}")
    for k, c in per_term.items():
        print(f"  {k:>14} vs true error: Pearson {c['pearson']:+.2f}, Spearman {c['spearman']:+.2f}")
    if h:
        print(f"best step {summary['best_step']} of {summary['steps_run']}; prepare {summary['prepare_s']:.0f} s, "
              f"adapt {summary['train_s']:.0f} s (with the study's ground-truth evaluations), "
              f"{summary['player_frames']} player-frames, {summary['windows']} windows; wall {wall:.0f} s")
        print(f"guard: {'adopted' if summary['adopted'] else 'NOT adopted (the source weights)'}: {summary['guard']}")
    if args.json:
        args.json.write_text(json.dumps({"simulated": True, "data": str(args.data), "rows": rows,
                                         "history": h, "correlation": corr, "per_term": per_term,
                                         "config": cfg.model_dump(mode="json"),
                                         "summary": {k: v for k, v in summary.items() if k != "history"}},
                                        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
