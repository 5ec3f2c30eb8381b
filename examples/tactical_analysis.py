"""Tactical analysis on top of fieldsdk: team shape, distances, speeds, sprints, jumps.

Embeds :class:`fieldsdk.Pipeline` in an analyst's script: run the pipeline on a clip,
then compute match physical and tactical metrics from the metric world skeletons.

    python examples/tactical_analysis.py                      # a generated clip (simulator data)
    python examples/tactical_analysis.py clip.video.json --out out/tactics
    python examples/tactical_analysis.py FIFA_DIR --sequence ARG_FRA_183303 --initializer box-height

Without a clip it generates one with ``fieldsdk.synth`` (or the tiny ``fieldsdk.toy``
scene where the simulator is not installed): numbers from it describe *generated* play,
not a real match.

Definitions (common in football physical reports):

* speed: of the root (hip midpoint) on the pitch plane, after a centred moving average of
  ``smooth_s`` seconds (per-frame estimates jitter; differentiating raw positions inflates
  both speed and distance);
* distance covered: the sum of those speeds over valid frames / fps;
* sprint: speed above 7 m/s (25.2 km/h) for at least ``min_sprint_s`` = 1 s;
* jump: the lowest foot joint more than ``jump_min_m`` above that player's median foot
  height for at least 0.1 s; the height is the apex of that clearance. Note the
  ``ray-ground`` initializer puts a foot on the pitch by construction, so it sees no
  jumps: use a learned refiner (or ``box-height``) for airborne players;
* team shape, per frame: convex hull area of the outfield positions, centroid, width
  (extent across, y) and depth (extent along, x).

Teams come from ``--teams`` (labels per track, comma-separated) or player ids of the
form ``TEAM-NUMBER``; otherwise players are grouped by the half they mostly stand in
("side -x" / "side +x").
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from fieldsdk import Pipeline, Result
from fieldsdk.joints import FOOT_JOINTS

SPRINT_SPEED = 7.0


# -- geometry of a group of players ---------------------------------------------------------
def convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices ``(H, 2)`` counter-clockwise of the convex hull of ``points`` ``(P, 2)`` (monotone chain)."""
    pts = np.unique(np.asarray(points, float), axis=0)
    if len(pts) < 3:
        return pts

    def turn(o, a, b) -> float:          # > 0: o -> a -> b turns counter-clockwise
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def polygon_area(vertices: np.ndarray) -> float:
    """Area of a simple polygon ``(H, 2)`` (shoelace); 0 for fewer than 3 vertices."""
    if len(vertices) < 3:
        return 0.0
    x, y = vertices[:, 0], vertices[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def team_shape(xy: np.ndarray, members: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame shape of one team.

    Args:
        xy: ``(T, N, 2)`` pitch positions, NaN where unknown.
        members: ``(N,)`` bool, the team's tracks.

    Returns:
        ``hull_area`` m^2, ``width`` (y extent) m, ``depth`` (x extent) m, ``centroid`` ``(T, 2)``,
        ``players`` seen; NaN where fewer than 3 are seen.
    """
    T = xy.shape[0]
    out = {k: np.full(T, np.nan) for k in ("hull_area", "width", "depth")}
    out["centroid"] = np.full((T, 2), np.nan)
    out["players"] = np.zeros(T, int)
    for f in range(T):
        p = xy[f, members]
        p = p[np.isfinite(p).all(-1)]
        out["players"][f] = len(p)
        if len(p) < 3:
            continue
        out["hull_area"][f] = polygon_area(convex_hull(p))
        out["width"][f] = np.ptp(p[:, 1])
        out["depth"][f] = np.ptp(p[:, 0])
        out["centroid"][f] = p.mean(0)
    return out


# -- motion of each player --------------------------------------------------------------------
def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average of ``x`` ``(T, N, D)`` over ``window`` frames within each valid run.

    Near a run's ends the window shrinks symmetrically, so uniform motion stays exactly
    uniform (a one-sided window would halve speeds at the ends of a clip or a gap).
    """
    out = np.full_like(x, np.nan, dtype=float)
    half = max(window // 2, 0)
    for p in range(x.shape[1]):
        ok = np.isfinite(x[:, p]).all(-1)
        for a, b in runs_above(ok, 1):
            seg = x[a:b, p].astype(float)
            c = np.concatenate((np.zeros((1, seg.shape[1])), np.cumsum(seg, axis=0)))
            i = np.arange(b - a)
            r = np.minimum(half, np.minimum(i, b - a - 1 - i))
            out[a:b, p] = (c[i + r + 1] - c[i - r]) / (2 * r + 1)[:, None]
    return out


def speeds(root_xy: np.ndarray, fps: float, smooth_s: float = 0.5) -> np.ndarray:
    """Ground speed ``(T, N)`` in m/s of roots ``(T, N, 2)``; NaN where a frame or its predecessor is missing."""
    xy = smooth(root_xy, max(int(round(smooth_s * fps)), 1))
    v = np.full(xy.shape[:2], np.nan)
    v[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=-1) * fps
    return v


def runs_above(mask: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of True runs in a 1D ``mask`` lasting at least ``min_len`` samples."""
    m = np.concatenate(([False], np.asarray(mask, bool), [False]))
    d = np.diff(m.astype(int))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops) if b - a >= min_len]


def sprints(speed: np.ndarray, fps: float, threshold: float = SPRINT_SPEED,
            min_sprint_s: float = 1.0) -> list[dict]:
    """Sprints of every player in ``speed`` ``(T, N)``: player, start/end time (s), peak and distance."""
    out = []
    for p in range(speed.shape[1]):
        v = speed[:, p]
        for a, b in runs_above(np.nan_to_num(v) > threshold, max(int(round(min_sprint_s * fps)), 1)):
            out.append({"player": p, "start_s": a / fps, "end_s": b / fps,
                        "peak_speed": float(np.nanmax(v[a:b])), "distance_m": float(np.nansum(v[a:b]) / fps)})
    return out


def jumps(joints: np.ndarray, fps: float, jump_min_m: float = 0.12, min_air_s: float = 0.1) -> list[dict]:
    """Jumps in world skeletons ``(T, N, 25, 3)``: player, take-off time, apex clearance (m)."""
    foot = np.nanmin(joints[..., list(FOOT_JOINTS), 2], axis=-1) if np.isfinite(joints).any() else \
        np.full(joints.shape[:2], np.nan)
    out = []
    for p in range(foot.shape[1]):
        h = foot[:, p]
        if not np.isfinite(h).any():
            continue
        clearance = h - np.nanmedian(h)
        for a, b in runs_above(np.nan_to_num(clearance) > jump_min_m, max(int(round(min_air_s * fps)), 1)):
            out.append({"player": p, "takeoff_s": a / fps, "height_m": float(np.nanmax(clearance[a:b]))})
    return out


# -- the report ---------------------------------------------------------------------------------
def team_labels(result: Result, teams: list[str] | None = None) -> list[str]:
    """A team label per track: given, from ``TEAM-NUMBER`` ids, or the half each mostly stands in."""
    N = result.valid.shape[1]
    if teams is not None:
        if len(teams) != N:
            raise SystemExit(f"--teams has {len(teams)} labels for {N} tracks")
        return list(teams)
    ids = result.player_ids or []
    if len(ids) == N and all("-" in i for i in ids):
        return [i.split("-", 1)[0] for i in ids]
    with np.errstate(invalid="ignore"):
        mean_x = np.nanmean(np.where(result.valid, result.root_world[..., 0], np.nan), axis=0)
    return ["side -x" if not x > 0 else "side +x" for x in mean_x]


def analyse(result: Result, teams: list[str] | None = None, smooth_s: float = 0.5) -> dict:
    """Every metric of this script for one result, as plain Python numbers."""
    fps = result.fps
    roots = np.where(result.valid[..., None], result.root_world.astype(float), np.nan)
    xy = roots[..., :2]
    v = speeds(xy, fps, smooth_s)
    labels = team_labels(result, teams)
    ids = result.player_ids or [str(i) for i in range(len(labels))]
    sp = sprints(v, fps)
    jp = jumps(result.joints_world.astype(float), fps)
    players = []
    for p, pid in enumerate(ids):
        players.append({
            "player": pid, "team": labels[p], "seen_s": float(result.valid[:, p].sum() / fps),
            "distance_m": float(np.nansum(v[:, p]) / fps),
            "top_speed": float(np.nanmax(v[:, p])) if np.isfinite(v[:, p]).any() else float("nan"),
            "sprints": sum(s["player"] == p for s in sp),
            "max_jump_m": max((j["height_m"] for j in jp if j["player"] == p), default=0.0),
        })
    shapes = {}
    for team in dict.fromkeys(labels):
        s = team_shape(xy, np.array([t == team for t in labels]))
        seen = s["players"] >= 3
        shapes[team] = {
            "frames_with_3_plus": int(seen.sum()),
            **{f"mean_{k}": float(np.nanmean(s[k])) if seen.any() else float("nan")
               for k in ("hull_area", "width", "depth")},
            "mean_centroid": [float(c) for c in np.nanmean(s["centroid"], axis=0)] if seen.any() else None,
        }
    return {"sequence": result.sequence, "seconds": result.valid.shape[0] / fps, "players": players,
            "teams": shapes, "sprints": [{**s, "player": ids[s["player"]]} for s in sp],
            "jumps": [{**j, "player": ids[j["player"]]} for j in jp]}


def format_report(report: dict) -> str:
    lines = [f"{report['sequence']}: {report['seconds']:.1f} s",
             f"{'player':>10} {'team':>8} {'seen s':>7} {'dist m':>7} {'top m/s':>8} {'sprints':>7} {'jump m':>6}"]
    for p in report["players"]:
        lines.append(f"{p['player']:>10} {p['team']:>8} {p['seen_s']:7.1f} {p['distance_m']:7.1f} "
                     f"{p['top_speed']:8.2f} {p['sprints']:7d} {p['max_jump_m']:6.2f}")
    lines.append(f"{'team':>10} {'frames':>7} {'hull m2':>8} {'width m':>8} {'depth m':>8}")
    for team, s in report["teams"].items():
        lines.append(f"{team:>10} {s['frames_with_3_plus']:7d} {s['mean_hull_area']:8.1f} "
                     f"{s['mean_width']:8.1f} {s['mean_depth']:8.1f}")
    return "\n".join(lines)


def synthetic_clip(seconds: float = 6.0, seed: int = 0):
    """A generated clip: the broadcast simulator where installed, else the toy scene (say which)."""
    try:
        from fieldsdk.synth import SynthConfig, generate_sequence
    except ImportError:
        from fieldsdk.toy import toy_sequence

        return toy_sequence(frames=int(seconds * 50), players=10, seed=seed, name="toy"), "fieldsdk.toy"
    return generate_sequence(SynthConfig(frames=int(seconds * 50)), seed=seed, name="synth"), "fieldsdk.synth"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("clip", nargs="?", help="video.json or FIFA directory (default: a generated clip)")
    ap.add_argument("--sequence", help="sequence name in a FIFA directory")
    ap.add_argument("--initializer", default="ray-ground")
    ap.add_argument("--refiner", default="none")
    ap.add_argument("--teams", help="comma-separated team label per track")
    ap.add_argument("--seconds", type=float, default=6.0, help="length of the generated clip")
    ap.add_argument("--out", type=Path, help="directory for report.json and pictures")
    args = ap.parse_args(argv)

    pipe = Pipeline(initializer=args.initializer, refiner=args.refiner)
    if args.clip is None:
        clip, origin = synthetic_clip(args.seconds)
        print(f"generated clip ({origin}): made-up play, not a real match")
    else:
        clip = pipe.load(args.clip, args.sequence)
    result = pipe.run(clip)
    report = analyse(result, args.teams.split(",") if args.teams else None)
    print(format_report(report))
    if args.out is not None:
        from fieldsdk import plots
        from fieldsdk.io.atomic import atomic_path

        args.out.mkdir(parents=True, exist_ok=True)
        with atomic_path(args.out / "report.json") as tmp:
            Path(tmp).write_text(json.dumps(report, indent=2))
        teams = team_labels(result, args.teams.split(",") if args.teams else None)
        plots.save_figure(plots.plot_trajectories(result, teams=teams), args.out / "trajectories.png")
        plots.save_figure(plots.plot_heatmap(result), args.out / "heatmap.png")
        print(f"wrote {args.out / 'report.json'}, trajectories.png, heatmap.png")
    return report


if __name__ == "__main__":
    main(sys.argv[1:])
