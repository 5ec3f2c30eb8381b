"""How fast is ``fieldsdk synth``? Simulation time per clip, by stage, and writing time.

    .venv/bin/python benchmarks/synth_speed.py [--frames 1500] [--repeats 3] [--motions DIR]

Prints a table (median of the repeats, wall-clock seconds, this machine). Simulated data.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from fieldsdk.io.fifa import write_fifa_dir
from fieldsdk.synth import SynthConfig, simulate
from fieldsdk.synth.report import ray_ground_errors


def _time(fn, repeats):
    """Median wall-clock and CPU seconds of ``fn`` (CPU time is robust to a busy shared machine)."""
    out, ts, cs = None, [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return (float(np.median(ts)), float(np.median(cs))), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--motions", type=Path, default=None, help="DeepMimic directory: also time mocap mode")
    args = ap.parse_args()
    rows = []
    modes = [("procedural", SynthConfig(frames=args.frames))]
    if args.motions is not None:
        cfg = SynthConfig(frames=args.frames)
        cfg.motion.source, cfg.motion.motions_dir = "mocap", args.motions
        modes.append(("mocap (DeepMimic)", cfg))
    for label, cfg in modes:
        t_sim, clip = _time(lambda: simulate(cfg, seed=0, name="bench"), args.repeats)
        seq = clip.sequence
        with tempfile.TemporaryDirectory() as d:
            t_write, _ = _time(lambda: write_fifa_dir(Path(d), [seq]), args.repeats)
        t_rg, _ = _time(lambda: ray_ground_errors(clip), args.repeats)
        rows.append((label, seq.num_frames, seq.num_players, t_sim, t_write, t_rg))
    head = (f"{'motion':<20} {'frames':>6} {'tracks':>6} {'simulate s (cpu)':>17} {'write s (cpu)':>14} "
            f"{'ray-ground s (cpu)':>19}")
    print(head)
    print("-" * len(head))
    for r in rows:
        cells = [f"{w:.2f} ({c:.2f})" for w, c in r[3:]]
        print(f"{r[0]:<20} {r[1]:>6} {r[2]:>6} {cells[0]:>17} {cells[1]:>14} {cells[2]:>19}")
    print("(22 players + referee simulated; tracks never in view are dropped; median of "
          f"{args.repeats} runs; simulated data)")


if __name__ == "__main__":
    main()
