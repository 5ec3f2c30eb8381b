"""Mirror test-time augmentation (``--refiner-opt mirror=true``) against without, paired on the same player-frames.

    python benchmarks/bench_mirror.py tcn D/val/val D/val2/val D/seed0/val ...

Per data set (FIFA-layout directories with ground truth): root error of the refiner alone
and with the default ``rts`` smoother, without and with the mirror pass, the paired
difference with − without (95 % interval, bootstrap over clips), the depth bias along the
line of sight, and the airborne frames (lowest true foot joint above
:data:`fieldsdk.core.joints.AIRBORNE_M`) both ways
(:func:`fieldsdk.evaluation.paired.player_frame_errors`: each refiner setting runs once
per clip, both smoothers see its output). Numbers on ``fieldsdk synth`` data are the
simulator's, not real footage.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from fieldsdk.evaluation.paired import compare, player_frame_errors

SMOOTHERS = {"alone": ("none", {}), "rts": ("rts", {})}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("refiner")
    ap.add_argument("data", nargs="+")
    ap.add_argument("--weights", default=None, help="weights file (default: the shipped ones)")
    ap.add_argument("--windowing", default="exact")
    ap.add_argument("--max-sequences", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    base = {"windowing": args.windowing} | ({"weights": args.weights} if args.weights else {})
    refiners = {"plain": (args.refiner, base), "mirror": (args.refiner, base | {"mirror": True})}
    print("| data | smoother | without, cm | with mirror, cm | with − without, cm [95 %] | depth bias without / with, cm "
          "| airborne without / with, cm |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for d in args.data:
        res = player_frame_errors(d, refiners, SMOOTHERS, max_sequences=args.max_sequences)
        for s in SMOOTHERS:
            a, b = res[("plain", s)], res[("mirror", s)]
            dif = compare(a, b)
            both = np.isfinite(a.root) & np.isfinite(b.root)
            air = both & a.airborne
            ma, mb = (100 * np.mean(e.root[both]) for e in (a, b))
            da, db = (100 * np.mean(e.depth[both]) for e in (a, b))
            aa, ab = ((100 * np.mean(e.root[air]) if air.any() else float("nan")) for e in (a, b))
            print(f"| {d} | {s} | {ma:.2f} | {mb:.2f} | {100 * dif.estimate:+.2f} [{100 * dif.low:+.2f}, "
                  f"{100 * dif.high:+.2f}] | {da:+.1f} / {db:+.1f} | {aa:.1f} / {ab:.1f} |", flush=True)


if __name__ == "__main__":
    main()
