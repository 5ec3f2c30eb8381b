"""Where a pipeline's remaining root error lives: slow or fast, along the line of sight or across.

    python benchmarks/error_timescales.py D/xfam/in-family D/xfam/drift ... [--refiner tcn]

Per data set (FIFA-layout directories or video.json files with ground truth), the pipeline
(`ray-ground` + REFINER + the default `rts` smoother) runs once per clip; then, over every
track span of at least 60 valid frames:

* the error vector split in time by a Gaussian low-pass (sigma 25 frames, 0.5 s at 50 fps):
  the mean length of the slow part and of the fast remainder;
* the error in camera axes: its component along the line of sight to the true root and the
  part across it;
* the output smoothed once more (Gaussian, sigma 2 / 4 / 8 frames) — would more smoothing
  help?
* the root moved onto the ray of the observed 2D hip midpoint at its own depth — would the
  2D hips fix the lateral part?

Each is the mean over player-frames, in cm. Simulator data unless the clips are your own.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from fieldsdk.core import geometry as geo
from fieldsdk.core.joints import root_of
from fieldsdk.evaluation.evaluator import load_sequences
from fieldsdk.pipeline import Pipeline

COLUMNS = ("root error", "slow (0.5 s low-pass)", "fast", "along the line of sight", "across",
           "+ Gaussian 2", "+ Gaussian 4", "+ Gaussian 8", "onto the 2D hip ray")
MIN_SPAN = 60


def spans(valid: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of each run of True in ``valid`` ``(T,)``."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], valid.astype(np.int8), [0]))))
    return list(zip(edges[::2], edges[1::2]))


def hip_ray_roots(seq, root_world: np.ndarray) -> np.ndarray:
    """Each root moved onto the ray of the observed 2D hip midpoint, its camera depth kept ``(T, N, 3)``."""
    c, o = seq.cameras, seq.observations
    T, N = o.shape
    X = np.einsum("tij,tnj->tni", c.R, root_world) + c.t[:, None]
    hip = 0.5 * (o.keypoints_2d[:, :, 9] + o.keypoints_2d[:, :, 12])
    K = torch.as_tensor(c.K)[:, None].expand(T, N, 3, 3)
    dist = torch.as_tensor(c.dist)[:, None].expand(T, N, 2)
    ray, _ = geo.pixel_rays(torch.as_tensor(hip)[..., None, :], K, dist)
    moved = ray[..., 0, :].numpy() * X[..., 2:3]
    return np.einsum("tji,tnj->tni", c.R, moved - c.t[:, None])


def set_row(data: str, pipe: Pipeline) -> list[float]:
    acc: list[list[np.ndarray]] = [[] for _ in COLUMNS]
    for seq in load_sequences(data):
        res = pipe.run(seq)
        w, gt = root_of(res.joints_world.astype(np.float64)), root_of(seq.joints_world_gt)   # scored as the metrics do
        snap = hip_ray_roots(seq, w)
        ok = res.valid & np.isfinite(w).all(-1) & np.isfinite(gt).all(-1)
        cam = seq.cameras
        for n in range(w.shape[1]):
            for a, b in spans(ok[:, n]):
                if b - a < MIN_SPAN:
                    continue
                e = w[a:b, n] - gt[a:b, n]
                slow = gaussian_filter1d(e, 25, axis=0, mode="nearest")
                e_cam = np.einsum("tij,tj->ti", cam.R[a:b], e)
                g_cam = np.einsum("tij,tj->ti", cam.R[a:b], gt[a:b, n]) + cam.t[a:b]
                sight = g_cam / np.linalg.norm(g_cam, axis=-1, keepdims=True)
                along = (e_cam * sight).sum(-1)
                parts = [e, slow, e - slow]
                out = [np.linalg.norm(p, axis=-1) for p in parts]
                out += [np.abs(along), np.linalg.norm(e_cam - along[:, None] * sight, axis=-1)]
                for sigma in (2, 4, 8):
                    sm = gaussian_filter1d(w[a:b, n], sigma, axis=0, mode="nearest")
                    out.append(np.linalg.norm(sm - gt[a:b, n], axis=-1))
                s = snap[a:b, n]
                s = np.where(np.isfinite(s), s, w[a:b, n])
                out.append(np.linalg.norm(s - gt[a:b, n], axis=-1))
                for col, v in zip(acc, out):
                    col.append(v)
    return [100 * float(np.concatenate(c).mean()) if c else float("nan") for c in acc]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="+")
    ap.add_argument("--refiner", default="tcn")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    pipe = Pipeline(refiner=args.refiner)
    print(f"ray-ground + {args.refiner} + rts, mean over player-frames of track spans >= {MIN_SPAN} frames, cm\n")
    print("| data | " + " | ".join(COLUMNS) + " |")
    print("| --- |" + " ---: |" * len(COLUMNS))
    for d in args.data:
        print(f"| {d} | " + " | ".join(f"{v:.2f}" for v in set_row(d, pipe)) + " |", flush=True)


if __name__ == "__main__":
    main()
