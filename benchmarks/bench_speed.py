"""Speed and scale (issue 13): one command, one table, every ratio measured in the same run.

    .venv/bin/python benchmarks/bench_speed.py [--threads 2] [--minutes 15,45,90] [--quick]

Rows (all inputs **simulated**, ``fieldsdk.synth``; 22 players):

* matmul peak: best of a few 2048² float32 ``torch.mm`` at the thread count used;
* threads: ray-ground and the TCN (``full``) at 1 and 2 torch threads;
* ``ray-ground`` (vectorised) vs :func:`fieldsdk.initializers.reference.ray_ground_loop`
  (the same maths and the same outputs, one player-frame at a time in Python; timed in
  turns, each the best of 5), and ``box-height`` (both references);
* each learned refiner and windowing (and ``exact`` with the mirror pass, the default):
  player-frames/s and video frames/s (22 players) of
  ``RefinerModel.refine`` (features included) and of the network alone, FLOPs per
  player-frame counted by ``torch.utils.flop_counter`` and achieved FLOP/s over the peak;
* training player-frames/s (TCN, batch 64, forward + backward + AdamW) in float32 and
  under bf16 autocast, with what ``bf16 = "auto"`` decides here;
* end to end: ``fieldsdk run MATCH -r tcn -R windowing=full -o match.npz`` with the
  default ``rts`` smoother (it streams: ``fieldsdk.smoothing.rts_stream``; ``--e2e-smoother
  none`` for none) on a 15-, 45- and 90-minute match (a simulated 60 s clip tiled to
  length, float32 FIFA layout), streamed in chunks into one result ``.npz``: wall time (start-up included) and peak
  resident memory of the ``fieldsdk`` process (``OMP_NUM_THREADS`` = ``--threads``);
* start-up: ``fieldsdk --help`` and ``fieldsdk plugins`` (best and median of 5 runs).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from timing import best_of  # benchmarks/timing.py (scripts run from their folder)

ROOT = Path(__file__).resolve().parents[1]


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def matmul_peak(n: int = 2048, repeat: int = 5) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    t, _ = best_of(repeat, lambda: torch.mm(a, b))
    return 2 * n ** 3 / t


def count_flops(net, x, m, e=None) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    with torch.inference_mode(), FlopCounterMode(display=False) as fc:
        net(x, m, e)
    return int(fc.get_total_flops())


# -- the match -----------------------------------------------------------------------------------
def write_match(root: Path, clip, frames: int, name: str = "match") -> Path:
    """``clip`` tiled to ``frames`` frames, written as a float32 FIFA-layout directory (bounded memory)."""
    from fieldsdk.streaming import _NpyAppender

    o, c = clip.observations, clip.cameras
    T, N = o.shape
    for sub in ("boxes", "skel_2d", "skel_3d", "cameras"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    skel2d = np.where(o.joint_valid[..., None], o.keypoints_2d, np.nan)
    outs = [(_NpyAppender(root / sub / f"{name}.npy", (frames, *a.shape[1:]), np.float32), a.astype(np.float32))
            for sub, a in (("boxes", o.boxes), ("skel_2d", skel2d), ("skel_3d", o.pose_3d))]
    for s in range(0, frames, T):
        for f, a in outs:
            f.append(a[:min(T, frames - s)])
    for f, _ in outs:
        f.close()
    idx = np.arange(frames) % T
    k = np.concatenate((c.dist, np.zeros((T, 3))), 1)
    np.savez(root / "cameras" / f"{name}.npz", K=c.K[idx], k=k[idx], R=c.R[idx], t=c.t[idx])
    (root / "sequences.txt").write_text(f"{name}\n")
    if clip.pitch_points is not None:
        np.savetxt(root / "pitch_points.txt", clip.pitch_points, fmt="%.4f")
    return root


def e2e_child(argv: list[str]) -> None:
    """Run in a fresh process: ``argv`` (a fieldsdk command) as a child; print its wall time and peak RSS."""
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}")
    print(json.dumps({"wall_s": wall, "peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}))


def startup(args: list[str], repeat: int = 5) -> tuple[float, float, float]:
    """Best and median wall seconds of ``fieldsdk ARGS``, and its median CPU seconds (user + system)."""
    exe = Path(sys.executable).parent / "fieldsdk"
    times, cpu = [], []
    for _ in range(repeat):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([str(exe), *args], capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return min(times), statistics.median(times), statistics.median(cpu)


def train_rows(args, row) -> None:
    """Training player-frames/s, float32 and bf16 autocast, and what bf16='auto' decides."""
    from fieldsdk.io.fifa import write_fifa_dir
    from fieldsdk.refiners.precision import micro_benchmark, resolve_bf16
    from fieldsdk.synth import SynthConfig, generate_sequence
    from fieldsdk.training import load_config, train

    prec = resolve_bf16("auto", "cpu", training=True)
    mb = micro_benchmark("cpu", training=True, seconds=0.3)
    row("bf16 micro-benchmark (train step of a TCN block)", f"bf16 {mb['bf16'] / mb['fp32']:.2f}x fp32",
        f"auto -> {prec.describe()}")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        tr = [generate_sequence(SynthConfig(frames=300), seed=s, name=f"tr{s}") for s in (1, 2)]
        write_fifa_dir(d / "data" / "train", tr)
        write_fifa_dir(d / "data" / "val", [generate_sequence(SynthConfig(frames=100), seed=3, name="va")])
        for bf16 in (False, True):
            steps = 3 if bf16 else 10
            cfg = load_config("tcn", {"optim.bf16": bf16, "optim.epochs": 1, "optim.steps_per_epoch": steps,
                                      "threads": args.threads})
            s = train(cfg, d / "data", d / f"run{bf16}", progress=False, log=lambda m: None)
            row(f"training tcn {'bf16' if bf16 else 'fp32'} (batch 64 windows)",
                f"{s['player_frames_per_s']:,.0f} player-frames/s", f"{steps} steps")


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--minutes", default="15,45,90", help="match lengths for the end-to-end rows ('' to skip)")
    ap.add_argument("--quick", action="store_true", help="short clips and fewer repeats (a smoke run)")
    ap.add_argument("--workdir", type=Path, default=None, help="where the matches go (default: a temp dir)")
    ap.add_argument("--only", default="peak,ray,threads,refiners,train,e2e,startup",
                    help="comma-separated sections to run (default: all)")
    ap.add_argument("--e2e-smoother", default="rts", help="smoother of the end-to-end runs (default: rts)")
    ap.add_argument("--e2e-child", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.e2e_child:
        e2e_child(args.e2e_child)
        return []
    torch.set_num_threads(args.threads)
    want = set(args.only.split(","))
    load_start = os.getloadavg()            # other jobs on the machine: reported with the table

    from fieldsdk.initializers.box_height import box_height_sequence
    from fieldsdk.initializers.ray_ground import ray_ground_sequence
    from fieldsdk.initializers.reference import ray_ground_loop
    from fieldsdk.refiners.weights import default_weights_path, load_model
    from fieldsdk.synth import SynthConfig, generate_sequence

    rows: list[tuple[str, str, str]] = []

    def row(step: str, value: str, note: str = "") -> None:
        rows.append((step, value, note))
        print(f"  {step}: {value} {note}", file=sys.stderr, flush=True)

    repeat = 1 if args.quick else 3
    frames = 300 if args.quick else 1500
    clip = generate_sequence(SynthConfig(frames=frames), seed=0, name="bench")
    T, N = clip.observations.shape
    pf = T * N
    peak = matmul_peak(1024 if args.quick else 2048) if want & {"peak", "refiners"} else float("nan")
    if want & {"peak", "refiners"}:
        row("matmul peak (torch.mm fp32)", f"{peak / 1e9:.1f} GFLOP/s", f"{args.threads} threads")

    # ray-ground vs the Python loop: timed in turns, each the best of as many timings, so that
    # both see the same share of a machine other jobs use (a preempted run cannot move the ratio)
    init = ray_ground_sequence(clip)
    if "ray" in want:
        small = clip.slice(slice(0, 50 if args.quick else 200))
        tries = 2 if args.quick else 5
        t_loop = t_vec = float("inf")
        for _ in range(tries):
            t_loop = min(t_loop, best_of(1, lambda: ray_ground_loop(small))[0])
            t, init = best_of(1, lambda: ray_ground_sequence(clip))
            t_vec = min(t_vec, t)
        loop_rate = small.observations.shape[0] * N / t_loop
        rate = pf / t_vec
        row("ray-ground, Python loop", f"{loop_rate:,.0f} player-frames/s", f"best of {tries}")
        row("ray-ground, vectorised", f"{rate:,.0f} player-frames/s",
            f"{rate / loop_rate:,.0f}x the loop (best of {tries}, in turns with it)")
        for ref in ("keypoints", "box"):
            t_bh, _ = best_of(repeat, lambda: box_height_sequence(clip, reference=ref))
            row(f"box-height ({ref} reference)", f"{pf / t_bh:,.0f} player-frames/s",
                f"{pf / t_bh / loop_rate:,.1f}x the ray-ground loop")

    # threads: the same work at 1 and 2 torch threads (decides what to recommend)
    if "threads" in want:
        tcn = load_model(default_weights_path("tcn"))
        for th in (1, 2):
            torch.set_num_threads(th)
            t_rg, _ = best_of(repeat, lambda: ray_ground_sequence(clip))
            t_tcn, _ = best_of(repeat, lambda: tcn.refine(clip, init, windowing="full"))
            row(f"{th} torch thread(s): ray-ground / tcn full refine",
                f"{pf / t_rg:,.0f} / {pf / t_tcn:,.0f} player-frames/s")
        torch.set_num_threads(args.threads)

    # refiners
    plan = (("tcn", ("exact", "stride", "full")), ("transformer", ("exact", "stride")), ("mlp", ("exact", "full")))
    for arch, modes in plan if "refiners" in want else ():
        model = load_model(default_weights_path(arch))
        x_all = torch.from_numpy(model.features(clip, init)).reshape(T * N, -1)
        for mode in modes:
            t, _ = best_of(repeat, lambda: model.refine(clip, init, windowing=mode))
            if model.frame_wise:                 # one row of every valid player-frame, whatever the windowing
                flat = torch.from_numpy(np.flatnonzero(init.valid.reshape(-1)))[None]
                vm, ext = torch.ones(flat.shape, dtype=torch.bool), None
                step = 1
            else:
                win, extent = model.windows(init.valid, mode)
                flat = torch.from_numpy(win.frames * N + win.player[:, None])
                vm = torch.from_numpy(init.valid.reshape(-1))[flat]
                ext = None if extent is None else torch.from_numpy(extent)
                if ext is not None:
                    vm = vm & ext
                step = max(1, 16384 // flat.shape[1])
            flops = sum(count_flops(model.net, x_all[flat[i:i + step]], vm[i:i + step],
                                    None if ext is None else ext[i:i + step])
                        for i in range(0, len(flat), step)) if not args.quick or arch == "tcn" else 0

            def net_only():
                with torch.inference_mode():
                    for i in range(0, len(flat), step):
                        model.net(x_all[flat[i:i + step]], vm[i:i + step], None if ext is None else ext[i:i + step])

            t_net, _ = best_of(repeat, net_only)
            fpf = flops / pf
            row(f"{arch} {mode}: refine (features + network)",
                f"{pf / t:,.0f} player-frames/s = {pf / t / 22:,.0f} video frames/s",
                f"{fpf * pf / t / 1e9:.1f} GFLOP/s = {100 * fpf * pf / t / peak:.0f} % of peak")
            row(f"{arch} {mode}: network alone",
                f"{pf / t_net:,.0f} player-frames/s = {pf / t_net / 22:,.0f} video frames/s",
                f"{fpf / 1e6:.2f} MFLOP/player-frame, {flops / t_net / 1e9:.1f} GFLOP/s = "
                f"{100 * flops / t_net / peak:.0f} % of peak")
            if mode == "exact" and model.frame_wise:     # the windowed path a frame-wise net skips
                model.net.frame_wise = False
                t_w, _ = best_of(repeat, lambda: model.refine(clip, init, windowing=mode))
                del model.net.frame_wise
                row(f"{arch} exact, windowed path (before it ran frame-wise)",
                    f"{pf / t_w:,.0f} player-frames/s = {pf / t_w / 22:,.0f} video frames/s",
                    f"frame-wise is {t_w / t:.2f} x faster, the same roots")
            if mode == "exact":                  # what --refiner-opt mirror=auto runs with exact windows
                t_m, _ = best_of(repeat, lambda: model.refine(clip, init, windowing=mode, mirror=True))
                row(f"{arch} exact + mirror (the default): refine",
                    f"{pf / t_m:,.0f} player-frames/s = {pf / t_m / 22:,.0f} video frames/s",
                    f"{t_m / t:.2f} x the time of exact alone; {2 * fpf * pf / t_m / 1e9:.1f} GFLOP/s = "
                    f"{100 * 2 * fpf * pf / t_m / peak:.0f} % of peak")

    # training fp32 vs bf16
    if "train" in want:
        train_rows(args, row)

    # end to end
    minutes = [int(m) for m in args.minutes.split(",") if m] if "e2e" in want else []
    if minutes:
        work = Path(args.workdir or tempfile.mkdtemp(prefix="fieldsdk-bench-"))
        src = generate_sequence(SynthConfig(frames=3000), seed=0, name="src")
        for mins in minutes:
            match = work / f"match{mins}"
            fr = mins * 60 * 50
            if not (match / "sequences.txt").is_file():
                write_match(match, src, fr)
            out = work / f"match{mins}.npz"
            exe = Path(sys.executable).parent / "fieldsdk"
            cmd = [sys.executable, __file__, "--e2e-child", str(exe), "run", str(match), "-r", "tcn",
                   "-R", "windowing=full", "--smoother", args.e2e_smoother, "-o", str(out), "-q"]
            p = subprocess.run(cmd, capture_output=True, text=True,
                               env={**os.environ, "OMP_NUM_THREADS": str(args.threads)})
            if p.returncode != 0:
                row(f"end to end {mins}-min match", "FAILED", p.stderr.strip().splitlines()[-1])
                continue
            r = json.loads(p.stdout.strip().splitlines()[-1])
            wall = r["wall_s"]
            row(f"end to end {mins}-min match ({fr:,} frames x 22, ray-ground + tcn full + {args.e2e_smoother})",
                f"{wall:.0f} s wall, peak RSS {r['peak_rss_mb']:,.0f} MB",
                f"{fr * 22 / wall:,.0f} player-frames/s, {fr / wall:,.0f} video frames/s, "
                f"output {out.stat().st_size / 1e9:.2f} GB")

    # start-up
    for cmd in (["--help"], ["plugins"]) if "startup" in want else ():
        b, med, cpu = startup(cmd, 3 if args.quick else 5)
        row(f"fieldsdk {' '.join(cmd)}", f"{b:.2f} s best, {med:.2f} s median wall",
            f"{cpu:.2f} s CPU (median)")

    load_end = os.getloadavg()
    print(f"\nmachine: {cpu_model()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{args.threads} threads; clip {T} frames x {N} tracks (simulated); load average "
          f"(1 min) {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end\n")
    print("| measurement | result | note |")
    print("| --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")
    return rows


if __name__ == "__main__":
    main()
