"""Throughput of the geometric initializers on ~1M player-frames, beside a per-player-frame loop.

    .venv/bin/python benchmarks/bench_initializer.py                 # 50,000 frames x 20 players
    .venv/bin/python benchmarks/bench_initializer.py --frames 5000   # quicker

Observations are synthetic (our own generator, noise-free template skeletons) seen by
"real-like" broadcast cameras drawn from the ranges measured on the FIFA Skeletal Tracking
Light 2026 cameras (focal 2,418-7,083 px, k1 0.08-0.99, k2 -1.06-3.33, centres y -88..-67 m,
z 11.8-19 m); 10 % of player-frames absent and 10 % with some foot keypoints missing.
Data are generated chunk by chunk (``--chunk-frames``) so peak memory stays bounded; only
the initializer calls are timed. The per-player-frame loop (``ray_ground_loop``: the same
maths in plain Python) is timed on a subset (``--loop-player-frames``) and checked against the
vectorised result on that subset. One table, ratio measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import time

import numpy as np
import torch
from tqdm import tqdm

from fieldsdk.core.data import Cameras, Observations, Sequence
from fieldsdk.initializers import box_height_sequence, ray_ground_sequence, skeleton_fit_sequence
from fieldsdk.initializers.reference import ray_ground_loop
from fieldsdk.core.joints import FOOT_JOINTS
from fieldsdk.synth.toy import template_skeleton

W, H = 1920, 1080
BODY = template_skeleton(np.zeros(2), 0.0)          # (25, 3) at the origin, heading 0, 1.75 m


def _look_at(C: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`fieldsdk.synth.toy.level_camera`: ``R`` ``(F, 3, 3)``, ``t`` ``(F, 3)``."""
    f = target - C
    f /= np.linalg.norm(f, axis=-1, keepdims=True)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    d = np.cross(f, r)
    R = np.stack((r, d, f), axis=1)
    return R, -np.einsum("fij,fj->fi", R, C)


def synthetic_chunk(frames: int, players: int, rng: np.random.Generator, name: str = "bench") -> Sequence:
    """``frames`` x ``players`` player-frames of template skeletons seen by real-like cameras."""
    F, N = frames, players
    C = np.stack((rng.uniform(-30, 30, F), rng.uniform(-88, -67, F), rng.uniform(11.8, 19.0, F)), -1)
    target = np.stack((rng.uniform(-40, 40, F), rng.uniform(-25, 25, F), np.zeros(F)), -1)
    R, t = _look_at(C, target)
    focal = rng.uniform(2418, 7083, F)
    K = np.zeros((F, 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = focal, focal, W / 2, H / 2, 1.0
    dist = np.stack((rng.uniform(0.08, 0.99, F), rng.uniform(-1.06, 3.33, F)), -1)
    # players around the look-at point, in view at these focal lengths
    spread = 1500.0 / focal[:, None] * np.linalg.norm(target - C, axis=-1)[:, None] / 2
    pos = target[:, None, :2] + rng.uniform(-1, 1, (F, N, 2)) * spread[..., None] * np.array([1.0, 0.4])
    head = rng.uniform(-np.pi, np.pi, (F, N))
    scale = rng.uniform(1.65, 1.95, (F, N)) / 1.75
    c, s = np.cos(head)[..., None], np.sin(head)[..., None]
    bx, by, bz = (BODY[None, None, :, i] * scale[..., None] for i in range(3))
    X = np.stack((pos[..., 0:1] + c * bx - s * by, pos[..., 1:2] + s * bx + c * by, bz), -1)
    X_cam = np.einsum("fij,fnkj->fnki", R, X) + t[:, None, None, :]
    xy = X_cam[..., :2] / X_cam[..., 2:3]
    r2 = (xy**2).sum(-1, keepdims=True)
    k1, k2 = dist[:, None, None, 0:1], dist[:, None, None, 1:2]
    uv = xy * (1 + k1 * r2 + k2 * r2**2) * focal[:, None, None, None] + np.array([W / 2, H / 2])
    boxes = np.concatenate((uv.min(2), uv.max(2)), -1)
    absent = rng.uniform(size=(F, N)) < 0.1
    boxes[absent], uv[absent] = np.nan, np.nan
    some_feet = rng.uniform(size=(F, N)) < 0.1
    drop = some_feet[..., None] & (rng.uniform(size=(F, N, len(FOOT_JOINTS))) < 0.5)
    feet = uv[:, :, list(FOOT_JOINTS)]
    feet[drop] = np.nan
    uv[:, :, list(FOOT_JOINTS)] = feet
    return Sequence(name=name, cameras=Cameras(K=K, R=R, t=t, dist=dist),
                    observations=Observations(boxes=boxes, keypoints_2d=uv, pose_3d=X_cam),
                    joints_world_gt=X, source="synthetic (fieldsdk benchmark generator)")


def _timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=50_000, help="frames T (default 50,000)")
    ap.add_argument("--players", type=int, default=20, help="players N per frame (default 20)")
    ap.add_argument("--chunk-frames", type=int, default=5_000, help="frames generated and timed per call")
    ap.add_argument("--loop-player-frames", type=int, default=20_000,
                    help="player-frames the per-player-frame Python loop is timed on")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repeats of the subset timings")
    ap.add_argument("--no-box-height", action="store_true", help="skip the box-height initializer")
    ap.add_argument("--no-skeleton-fit", action="store_true", help="skip the skeleton-fit initializer")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    T, N = args.frames, args.players
    total = T * N

    # warm-up (first-call overheads of torch/kornia are not throughput)
    warm = synthetic_chunk(20, N, rng)
    ray_ground_sequence(warm)
    others = {name: fn for name, fn, skip in (("box-height", box_height_sequence, args.no_box_height),
                                               ("skeleton-fit", skeleton_fit_sequence, args.no_skeleton_fit))
              if not skip}
    for fn in others.values():
        fn(warm)

    times = {"ray-ground": 0.0, **{k: 0.0 for k in others}}
    valid = {"ray-ground": 0, **{k: 0 for k in others}}
    loop_frames = max(1, min(T, args.chunk_frames, args.loop_player_frames // N))
    loop_seq = None
    done = 0
    with tqdm(total=total, unit="pf", unit_scale=True, desc="player-frames") as bar:
        while done < T:
            F = min(args.chunk_frames, T - done)
            seq = synthetic_chunk(F, N, rng, name=f"chunk{done}")
            if loop_seq is None:
                loop_seq = seq.slice(slice(0, min(loop_frames, F)))
            est, dt = _timed(ray_ground_sequence, seq)
            times["ray-ground"] += dt
            valid["ray-ground"] += int(est.valid.sum())
            for name, fn in others.items():
                est, dt = _timed(fn, seq)
                times[name] += dt
                valid[name] += int(est.valid.sum())
            done += F
            bar.update(F * N)
            del seq, est

    # the ratio: the loop and the vectorised code on the same subset, interleaved, best of
    # --repeats each (the machines these run on are shared: load moves during a run)
    loop_pf = loop_seq.num_frames * N
    vec_times, loop_times = [], []
    for _ in range(args.repeats):
        vec_est, dt = _timed(ray_ground_sequence, loop_seq)
        vec_times.append(dt)
        loop_est, dt = _timed(ray_ground_loop, loop_seq)
        loop_times.append(dt)
    same_codes = bool((vec_est.code == loop_est.code).all())
    max_diff = float(np.nanmax(np.abs(vec_est.root_cam - loop_est.root_cam)))
    loop_rate = loop_pf / min(loop_times)

    rows = [("ray-ground, vectorised (torch)", total, times["ray-ground"], valid["ray-ground"], True)]
    for name in others:
        kind = "torch" if name == "box-height" else "numpy, two fits, held scale"
        rows.append((f"{name}, vectorised ({kind})", total, times[name], valid[name], False))
    rows.append((f"ray-ground, vectorised, subset, best of {args.repeats}", loop_pf, min(vec_times),
                 int(vec_est.valid.sum()), True))
    rows.append((f"ray-ground, per-player-frame loop, best of {args.repeats}", loop_pf, min(loop_times),
                 int(loop_est.valid.sum()), True))

    print()
    print(f"data: synthetic (ours), {T:,} frames x {N} players = {total:,} player-frames, real-like cameras; "
          f"the Python loop is timed on the first {loop_pf:,} player-frames (subset)")
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"machine: {os.cpu_count()} CPUs ({platform.machine()}), load average {load}; torch {torch.__version__}, "
          f"{torch.get_num_threads()} intra-op thread(s), float64")
    print()
    cols = ("initializer", "player-frames", "valid", "seconds", "player-frames/s", "vs loop")
    widths = (54, 13, 9, 8, 15, 8)
    print("| " + " | ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cols, widths))) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for name, pf, dt, nv, comparable in rows:
        rate = pf / dt
        ratio = f"{rate / loop_rate:.1f}x" if comparable else "-"
        print(f"| {name:<54} | {pf:>13,} | {nv:>9,} | {dt:>8.2f} | {rate:>15,.0f} | {ratio:>8} |")
    print()
    print(f"vs loop: player-frames/s over the loop's best; box-height and skeleton-fit have no loop twin. On the subset the "
          f"vectorised and loop results agree: codes identical {same_codes}, max |root difference| {max_diff:.2e} m")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory: {peak:,.0f} MiB (data generated {args.chunk_frames:,} frames at a time)")


if __name__ == "__main__":
    main()
