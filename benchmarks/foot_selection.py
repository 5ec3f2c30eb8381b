"""How much of geometry's depth bias is the choice of the foot: the lowest noisy 2D keypoint, or the foot the 3D pose puts lowest.

    python benchmarks/foot_selection.py SET [SET ...] [--smoother rts] [--rule pose|pose-band|skeleton-fit] [--boot 500]

``ray-ground`` (the paper's rule) casts the ray through the foot keypoint lowest *in the
image*: the maximum of up to eight noisy ``v``. A maximum of noisy values sits below the
true one, by more the noisier they are, so the ray meets the pitch nearer the camera and the
root comes out too near — a bias that depends on the 2D detector's noise, which a learned
residual then learns to undo for the detector it was trained on. The other rule here picks
the foot joint from the relative 3D pose instead: its offsets from the root turned into
pitch axes by the camera's rotation (``R^T``), the lowest of the valid feet; the ray then goes
through that joint's 2D keypoint (no maximum over noisy values; ``ray-ground -I foot=pose``,
every other step the same). ``--rule pose-band`` compares the rule between the two instead:
the lowest in the image among the feet the pose puts within 3 cm of its lowest (``ray-ground
-I foot=pose-band``), and ``--rule skeleton-fit`` the initializer that takes no foot keypoint at
face value: the whole relative skeleton fitted to every joint's ray, its lowest feet on the pitch
(``--initializer skeleton-fit``). Geometry only, no refiner: the shipped refiners were trained on the
first rule's roots. Simulator data unless the clips are your own.
"""

from __future__ import annotations

import argparse

from fieldsdk import Pipeline
from fieldsdk.evaluation.evaluator import difference, evaluate_pipeline, load_sequences, summarize


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sets", nargs="+", help="FIFA-layout sets with ground truth")
    ap.add_argument("--smoother", default="none", help="smoother after the geometry (default none)")
    ap.add_argument("--rule", choices=("pose", "pose-band", "skeleton-fit"), default="pose", help="the rule compared with image")
    ap.add_argument("--boot", type=int, default=500, help="bootstrap resamples")
    args = ap.parse_args(argv)
    pipe = Pipeline(initializer="ray-ground", refiner="none", smoother=args.smoother)
    if args.rule == "skeleton-fit":
        other = Pipeline(initializer="skeleton-fit", refiner="none", smoother=args.smoother)
    else:
        other = Pipeline(initializer="ray-ground", initializer_config={"foot": args.rule}, refiner="none",
                         smoother=args.smoother)
    print(f"ray-ground, smoother {args.smoother}; cm [95 % interval, sequence bootstrap; differences paired]\n")
    print(f"| set | root error, image rule (the paper's) | {args.rule} rule | {args.rule} − image "
          f"| depth bias, image | depth bias, {args.rule} |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for path in args.sets:
        seqs = load_sequences(path)
        a = evaluate_pipeline(seqs, pipe, label="image")
        b = evaluate_pipeline(seqs, other, label=args.rule)
        sa, sb = summarize(a, n_boot=args.boot), summarize(b, n_boot=args.boot)
        d = difference(a, b, n_boot=args.boot)
        cell = lambda s, k: s["metrics"][k].format(2, "cm")          # noqa: E731
        print(f"| {path} | {cell(sa, 'root')} | {cell(sb, 'root')} | {d['root'].format(2, 'cm')} "
              f"| {cell(sa, 'depth_bias')} | {cell(sb, 'depth_bias')} |", flush=True)


if __name__ == "__main__":
    main()
