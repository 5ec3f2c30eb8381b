"""The ``rts`` smoother with its flight step against without, paired on the same player-frames.

    python benchmarks/bench_flights.py tcn D/xfam/in-family D/xfam/drift ...

Per data set (FIFA-layout directories with ground truth): root error with − without the
``flights`` step (95 % interval, bootstrap over clips) and the airborne frames' error (lowest
true foot joint above 20 cm, the cross-family study's definition) both ways. The first
argument is the refiner (``none`` for geometry only).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from fieldsdk.core.joints import FOOT_JOINTS
from fieldsdk.evaluation.evaluator import difference, evaluate_pipeline, load_sequences
from fieldsdk.pipeline import Pipeline

#: lowest true foot joint above this (metres): airborne
AIRBORNE_M = 0.2


def airborne_mask(seqs) -> np.ndarray:
    """``(sum T x N,)`` bool in the evaluator's player-frame order."""
    out = []
    for s in seqs:
        with np.errstate(invalid="ignore"):
            feet = s.joints_world_gt[:, :, list(FOOT_JOINTS), 2]
            lowest = np.min(np.where(np.isfinite(feet), feet, np.inf), axis=-1)
        out.append((np.isfinite(lowest) & (lowest > AIRBORNE_M)).ravel())
    return np.concatenate(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("refiner")
    ap.add_argument("data", nargs="+")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"| data | root error with − without flights, cm | airborne with / without, cm | airborne player-frames |")
    print("| --- | ---: | ---: | ---: |")
    for d in args.data:
        seqs = load_sequences(d)
        on = evaluate_pipeline(seqs, Pipeline(refiner=args.refiner, smoother="rts"), label="with")
        off = evaluate_pipeline(seqs, Pipeline(refiner=args.refiner, smoother="rts",
                                               smoother_config={"flights": False}), label="without")
        dif = difference(off, on)["root"]
        a, b = on.values("root"), off.values("root")
        air = airborne_mask(seqs) & np.isfinite(a) & np.isfinite(b)
        print(f"| {d} | {dif.estimate:+.2f} [{dif.low:+.2f}, {dif.high:+.2f}] | "
              f"{np.mean(a[air]) if air.any() else float('nan'):.1f} / "
              f"{np.mean(b[air]) if air.any() else float('nan'):.1f} | {int(air.sum()):,} |", flush=True)


if __name__ == "__main__":
    main()
