"""Which kind of upstream output makes a held-out set hard: swap it in from the set's twin.

    python benchmarks/swap_observations.py D/xfam/blind D/xfam/blind-twin [--model tcn=tcn ...]

A cross-family set and its in-family twin (``fieldsdk study --cross-family``: the same seed,
cameras, motion and ground truth, observed through the training families) differ only in
their observations. Taking each kind — 2D keypoints, relative 3D pose, boxes — from one or
the other gives 8 mixtures; the pipeline (``ray-ground`` + each model's refiner + the default ``rts``
smoother) runs on each and the table shows the root error with its 95 % sequence-cluster
bootstrap interval. A player-frame enters every mixture only where both sets observe it
(a detector may miss players the other sees), so the corner rows can differ slightly from
the study's. Simulator data unless the clips are your own.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from fieldsdk import Pipeline
from fieldsdk.core.data import Observations, Sequence
from fieldsdk.evaluation.cross_family.study import parse_model
from fieldsdk.evaluation.evaluator import evaluate_pipeline, load_sequences, summarize

KINDS = ("2D keypoints", "3D pose", "boxes")


def mix(held_out: Sequence, twin: Sequence, take: tuple[bool, bool, bool]) -> Sequence:
    """``twin`` with the kinds flagged in ``take`` (2D, 3D, boxes) from ``held_out``; only the
    player-frames both observe."""
    a, b = held_out.observations, twin.observations
    both = a.present & b.present
    arrays = []
    for flag, name in zip(take, ("keypoints_2d", "pose_3d", "boxes")):
        x = np.array(getattr(a if flag else b, name), dtype=float)
        x[~both] = np.nan
        arrays.append(x)
    obs = Observations(keypoints_2d=arrays[0], pose_3d=arrays[1], boxes=arrays[2])
    return twin.model_copy(update={"observations": obs})


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("held_out", help="a held-out set (FIFA layout)")
    ap.add_argument("twin", help="its in-family twin (the same clips, training families)")
    ap.add_argument("--model", action="append", default=None,
                    help="LABEL=REFINER[:WEIGHTS] as in fieldsdk study --model (repeatable; default tcn=tcn)")
    ap.add_argument("--boot", type=int, default=500, help="bootstrap resamples")
    args = ap.parse_args(argv)
    held = {s.name: s for s in load_sequences(args.held_out)}
    twin = {s.name: s for s in load_sequences(args.twin)}
    names = sorted(set(held) & set(twin))
    if not names:
        raise SystemExit(f"no clip is in both {args.held_out} and {args.twin}")
    print(f"{len(names)} clips; root error cm [95 % interval], ray-ground + refiner + rts\n")
    models = [parse_model(m) for m in (args.model or ["tcn=tcn"])]
    print("| " + " | ".join(f"{k} from" for k in KINDS) + " | " + " | ".join(m.label for m in models) + " |")
    print("|" + " --- |" * (len(KINDS) + len(models)))
    pipes = [Pipeline(initializer="ray-ground", refiner=m.refiner, refiner_config=dict(m.config)) for m in models]
    for take in itertools.product((False, True), repeat=3):
        seqs = [mix(held[n], twin[n], take) for n in names]
        cells = []
        for p in pipes:
            s = summarize(evaluate_pipeline(seqs, p), n_boot=args.boot)
            cells.append(s["metrics"]["root"].format(2, "cm"))
        label = ["held out" if t else "twin" for t in take]
        print("| " + " | ".join(label) + " | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
