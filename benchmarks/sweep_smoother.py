"""The ``rts`` smoother's settings swept behind one refiner, whose output is computed once per clip.

    python benchmarks/sweep_smoother.py tcn D/val/val D/val2/val D/seed0/val \\
        --grid '{}' '{"noise_scale": 1.0, "q_horizontal": 0.5, "q_vertical": 5000}'

Each ``--grid`` entry is a JSON object of :class:`fieldsdk.smoothing.rts.RTSParams` fields
(``{}``: the defaults). Prints the mean root error (cm) per data set and their sum. Sweep on
validation data only: the settings chosen here are then measured on the test sets.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from tqdm.auto import tqdm

from fieldsdk.core import geometry as geo
from fieldsdk.core.joints import root_of
from fieldsdk.evaluation.evaluator import load_sequences
from fieldsdk.pipeline import Pipeline
from fieldsdk.smoothing.rts import RTSParams, smooth_world_roots


def refined_tracks(refiner: str, data: str) -> list[tuple]:
    """Per clip: world roots of ``refiner`` (no smoother), validity, camera centres, fps, true roots."""
    pipe = Pipeline(refiner=refiner, smoother="none")
    out = []
    for s in tqdm(load_sequences(data), desc=data, leave=False):
        r = pipe.run(s)
        w = geo.camera_to_world(torch.from_numpy(r.root_cam.astype(np.float64)), torch.from_numpy(s.cameras.R),
                                torch.from_numpy(s.cameras.t)).numpy()
        out.append((w, r.valid & np.isfinite(w).all(-1), s.cameras.centers, s.fps, root_of(s.joints_world_gt)))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("refiner")
    ap.add_argument("data", nargs="+")
    ap.add_argument("--grid", nargs="+", default=["{}"], help="JSON objects of RTSParams fields")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    sets = {d: refined_tracks(args.refiner, d) for d in args.data}
    print("| settings | " + " | ".join(args.data) + " | sum |")
    print("| --- |" + " ---: |" * (len(args.data) + 1))
    for g in args.grid:
        params = RTSParams(**json.loads(g))
        errs = []
        for tracks in sets.values():
            e = np.concatenate([np.linalg.norm(smooth_world_roots(w, v, c, fps, params) - gt, axis=-1).ravel()
                                for w, v, c, fps, gt in tracks])
            errs.append(100 * np.nanmean(e))
        print(f"| `{g}` | " + " | ".join(f"{x:.2f}" for x in errs) + f" | {sum(errs):.2f} |", flush=True)


if __name__ == "__main__":
    main()
