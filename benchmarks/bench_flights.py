"""The ``rts`` smoother with its flight step against without, paired on the same player-frames.

    python benchmarks/bench_flights.py tcn D/xfam/in-family D/xfam/drift ...

Per data set (FIFA-layout directories with ground truth): root error with − without the
``flights`` step (95 % interval, bootstrap over clips) and the airborne frames' error (lowest
true foot joint above :data:`fieldsdk.core.joints.AIRBORNE_M`, the cross-family study's
definition) both ways. The first argument is the refiner (``none`` for geometry only); it
runs once per clip and both smoothers see its output
(:func:`fieldsdk.evaluation.paired.player_frame_errors`).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from fieldsdk.evaluation.paired import compare, player_frame_errors

SMOOTHERS = {"with": ("rts", {}), "without": ("rts", {"flights": False})}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("refiner")
    ap.add_argument("data", nargs="+")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print("| data | root error with − without flights, cm | airborne with / without, cm | airborne player-frames |")
    print("| --- | ---: | ---: | ---: |")
    for d in args.data:
        res = player_frame_errors(d, {"r": (args.refiner, {})}, SMOOTHERS)
        on, off = res[("r", "with")], res[("r", "without")]
        dif = compare(off, on)
        air = on.airborne & np.isfinite(on.root) & np.isfinite(off.root)
        a, b = (100 * np.mean(e.root[air]) if air.any() else float("nan") for e in (on, off))
        print(f"| {d} | {100 * dif.estimate:+.2f} [{100 * dif.low:+.2f}, {100 * dif.high:+.2f}] | "
              f"{a:.1f} / {b:.1f} | {int(air.sum()):,} |", flush=True)


if __name__ == "__main__":
    main()
