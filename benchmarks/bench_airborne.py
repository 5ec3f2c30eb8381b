"""Airborne players: root error binned by foot clearance, for initializer x refiner pairs.

The paper's main failure is the airborne player (jumps, headers): ray-ground assumes the
lowest foot is on the pitch. This prints one table — mean root error (cm) per bin of the
ground-truth foot clearance (height of the lowest foot joint) — and draws the error curves.

    .venv/bin/python benchmarks/bench_airborne.py data/synth/test [--figure docs/img/airborne.png]
    .venv/bin/python benchmarks/bench_airborne.py D/xfam/drift-jumps D/xfam/bone-bias-jumps \
        --rows ray-ground+none+none ray-ground+none ray-ground+tcn+none ray-ground+tcn --figure F.png

A row is ``[LABEL=]INIT+REFINER[:WEIGHTS][+SMOOTHER]`` (the smoother defaults to the
pipeline's, ``rts``); several data directories are pooled.

The data is our simulator's (``fieldsdk synth``), not real: the real FIFA ground truth is
not available here. Rows whose refiner has no weights installed are reported and skipped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fieldsdk import Pipeline
from fieldsdk.core.errors import FieldsdkError
from fieldsdk.io.fifa import read_sequence, sequence_names
from fieldsdk.core.joints import foot_clearance, root_of

BINS = (0.0, 0.05, 0.15, 0.30, 0.60)
DEFAULT_ROWS = ("ray-ground+none", "contact-aware+none",
                "ray-ground+tcn", "contact-aware+tcn")


def binned_errors(pred_root: np.ndarray, gt_root: np.ndarray, clearance: np.ndarray,
                  bins=BINS) -> list[tuple[int, float]]:
    """(count, mean error cm) per clearance bin; the last bin is closed."""
    err = np.linalg.norm(pred_root - gt_root, axis=-1)
    ok = np.isfinite(err) & np.isfinite(clearance)
    out = []
    for i, (lo, hi) in enumerate(zip(bins[:-1], bins[1:])):
        upper = clearance <= hi if i == len(bins) - 2 else clearance < hi
        m = ok & (clearance >= lo) & upper
        out.append((int(m.sum()), float(err[m].mean() * 100) if m.any() else float("nan")))
    out.append((int(ok.sum()), float(err[ok].mean() * 100) if ok.any() else float("nan")))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path, nargs="+",
                    help="FIFA-layout directories with joints_3d_gt (e.g. data/synth/test), pooled")
    ap.add_argument("--rows", nargs="+", default=list(DEFAULT_ROWS), metavar="[LABEL=]INIT+REFINER[:WEIGHTS][+SMOOTHER]",
                    help="pipelines to compare; WEIGHTS: a refiner weights file instead of the shipped one; "
                         "SMOOTHER: default the pipeline's (rts)")
    ap.add_argument("--title", default="Airborne players (simulated test split)", help="the figure's title")
    ap.add_argument("--max-sequences", type=int, default=None)
    ap.add_argument("--figure", type=Path, default=None, help="write the error-vs-clearance plot here")
    args = ap.parse_args(argv)

    names = [(d, n) for d in args.data for n in sequence_names(d)[: args.max_sequences]]
    seqs = [read_sequence(d, n) for d, n in tqdm(names, desc="loading", leave=False)]
    gt_root = np.concatenate([root_of(s.joints_world_gt).reshape(-1, 3) for s in seqs])
    clearance = np.concatenate([foot_clearance(s.joints_world_gt).ravel() for s in seqs])
    table = {}
    for row in args.rows:
        label, _, spec = row.rpartition("=")
        init, _, rest = spec.partition("+")
        ref, _, smoother = rest.partition("+")
        ref, _, weights = ref.partition(":")
        row = label or spec
        try:
            pipe = Pipeline(initializer=init, refiner=ref or "none",
                            refiner_config={"weights": weights} if weights else {},
                            **({"smoother": smoother} if smoother else {}))
            roots = [pipe.process(s).root_world.reshape(-1, 3) for s in tqdm(seqs, desc=row, leave=False)]
        except FieldsdkError as exc:
            print(f"skipped {row}: {exc}", file=sys.stderr)
            continue
        table[row] = binned_errors(np.concatenate(roots).astype(np.float64), gt_root, clearance)

    labels = [f"{lo:.2f}-{hi:.2f} m" for lo, hi in zip(BINS[:-1], BINS[1:])] + ["all"]
    counts = next(iter(table.values()))
    print(f"Root error (cm) by ground-truth foot clearance on {', '.join(map(str, args.data))} "
          f"({len(seqs)} simulated clips; our simulator's data, not real)")
    head = ["initializer+refiner"] + [f"{lab} (n={n})" for lab, (n, _) in zip(labels, counts)]
    rows = [[name] + [f"{e:.1f}" for _, e in vals] for name, vals in table.items()]
    w = [max(len(r[i]) for r in [head] + rows) for i in range(len(head))]
    for r in [head] + rows:
        print(" | ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r)))
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from fieldsdk.io.atomic import atomic_path

        mids = [(lo + hi) / 2 for lo, hi in zip(BINS[:-1], BINS[1:])]
        fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
        for name, vals in table.items():
            ax.plot(mids, [e for _, e in vals[:-1]], marker="o", label=name)
        ax.set_xlabel("ground-truth foot clearance (m, bin centre)")
        ax.set_ylabel("mean root error (cm)")
        ax.set_title(args.title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        with atomic_path(args.figure) as tmp:
            fig.savefig(tmp, format="png")
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
