"""How the simulator's boxes compare with the real FIFA broadcast boxes (label-free, real data).

The real clips in ``../shared/data/fifa-light-2026`` carry boxes and calibrated cameras but no
keypoints, so the boxes are measured against the camera alone:

* **apparent height** (m): the box's bottom-centre pixel is cast onto the pitch (z = 0); the
  height on the vertical through that point where the top-centre pixel's ray passes closest
  is how tall the box stands on the player. The real files publish the rotation of the
  first frame only, so real boxes are measured on frame 0 (every simulated frame has its
  camera: every 25th is used).
* **jitter**: the median frame-to-frame change of the box height and the median absolute
  second difference of its bottom edge (:func:`fieldsdk.refiners.box_convention.box_jitter`,
  what the refiners' ``box_convention`` reads), both over the box height (boxes of >= 40 px,
  wholly inside the image).
* **aspect**: width over height (median and quartiles).

Usage::

    python benchmarks/real_boxes.py SIM_DIR [SIM_DIR ...] [--shared-data DIR]

prints one row for the real boxes and one per simulated set (any directory ``fieldsdk
evaluate`` reads). The simulated rows are simulator data.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from fieldsdk.refiners.box_convention import box_jitter

INSIDE_MARGIN_PX = 2.0
MIN_HEIGHT_PX = 40.0
SIM_FRAME_STEP = 25


def _rays(px: np.ndarray, K: np.ndarray, dist5: np.ndarray, R: np.ndarray, t: np.ndarray):
    n = cv2.undistortPoints(px.reshape(-1, 1, 2).astype(np.float64), K, dist5).reshape(-1, 2)
    return -R.T @ t, (R.T @ np.c_[n, np.ones(len(n))].T).T


def apparent_heights(boxes: np.ndarray, K: np.ndarray, dist5: np.ndarray, R: np.ndarray,
                     t: np.ndarray) -> np.ndarray:
    """Apparent heights ``(M',)`` in metres of XYXY boxes ``(M, 4)`` seen by one camera
    (``X_cam = R X + t``, OpenCV distortion ``dist5``); boxes whose bottom ray misses the pitch
    are left out."""
    if len(boxes) == 0:
        return np.zeros(0)
    cx = 0.5 * (boxes[:, 0] + boxes[:, 2])
    C, d_bot = _rays(np.c_[cx, boxes[:, 3]], K, dist5, R, t)
    _, d_top = _rays(np.c_[cx, boxes[:, 1]], K, dist5, R, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -C[2] / d_bot[:, 2]
        ground = C + s[:, None] * d_bot
        # closest approach of the top ray C + u d_top and the vertical ground + h e_z
        w0 = C - ground
        a = (d_top * d_top).sum(1)
        b = d_top[:, 2]
        d = (d_top * w0).sum(1)
        h = (a * w0[:, 2] - b * d) / (a - b * b)
    ok = (s > 0) & np.isfinite(h)
    return h[ok]


def _inside(b: np.ndarray, size=(1920, 1080)) -> np.ndarray:
    m = INSIDE_MARGIN_PX
    return (b[..., 0] > m) & (b[..., 2] < size[0] - m) & (b[..., 1] > m) & (b[..., 3] < size[1] - m)


def box_dynamics(boxes: np.ndarray) -> tuple[float, float, float, float, float]:
    """``(median |dh|/h, median |d2 bottom|/h, aspect p50, p25, p75)`` of boxes ``(T, N, 4)``."""
    B = np.asarray(boxes, dtype=np.float64)
    h = B[..., 3] - B[..., 1]
    ok = _inside(B) & (h > MIN_HEIGHT_PX)
    with np.errstate(divide="ignore", invalid="ignore"):
        dh = (np.abs(np.diff(h, axis=0)) / h[1:])[ok[1:] & ok[:-1]]
        d2 = box_jitter(B)[1:-1][ok[2:] & ok[1:-1] & ok[:-2]]     # the refiners' jitter measure
        aspect = ((B[..., 2] - B[..., 0]) / h)[ok]
    return (float(np.nanmedian(dh)), float(np.nanmedian(d2)), *(float(np.nanpercentile(aspect, q)) for q in (50, 25, 75)))


def _frame_boxes(B: np.ndarray) -> np.ndarray:
    B = B[np.isfinite(B).all(1)]
    return B[_inside(B) & (B[:, 3] - B[:, 1] > MIN_HEIGHT_PX)]


def real_statistics(fifa_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Apparent heights (frame 0 of every clip) and per-clip dynamics ``(clips, 5)`` of the real boxes."""
    heights, dyn = [], []
    for path in sorted(glob.glob(str(fifa_dir / "boxes" / "*.npy"))):
        name = os.path.basename(path)[:-4]
        B = np.load(path, allow_pickle=False)
        cam = np.load(fifa_dir / "cameras" / f"{name}.npz", allow_pickle=False)
        heights.append(apparent_heights(_frame_boxes(B[0]), cam["K"][0], cam["k"][0], cam["R"][0], cam["t"][0]))
        dyn.append(box_dynamics(B))
    return np.concatenate(heights) if heights else np.zeros(0), np.asarray(dyn)


def simulated_statistics(root: str) -> tuple[np.ndarray, np.ndarray]:
    """The same for the sequences under ``root`` (every :data:`SIM_FRAME_STEP`-th frame for heights)."""
    from fieldsdk.evaluation.evaluator import load_sequences

    heights, dyn = [], []
    for seq in load_sequences(root):
        c, B = seq.cameras, np.asarray(seq.observations.boxes, dtype=np.float64)
        for f in range(0, B.shape[0], SIM_FRAME_STEP):
            d5 = np.r_[c.dist[f], 0.0, 0.0, 0.0]
            heights.append(apparent_heights(_frame_boxes(B[f]), c.K[f], d5, c.R[f], c.t[f]))
        dyn.append(box_dynamics(B))
    return np.concatenate(heights), np.asarray(dyn)


def _row(name: str, h: np.ndarray, dyn: np.ndarray) -> str:
    q = np.percentile(h, [25, 50, 75]) if len(h) else [np.nan] * 3
    d = dyn.mean(0)
    return (f"| {name} | {len(h)} | {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} | {d[0]:.4f} | {d[1]:.4f} | "
            f"{d[2]:.3f} ({d[3]:.3f}-{d[4]:.3f}) |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sim", nargs="*", help="simulated sets to compare (directories of sequences)")
    ap.add_argument("--shared-data", default=os.environ.get("FIELDSDK_SHARED_DATA", "../shared/data"))
    args = ap.parse_args(argv)
    fifa = Path(args.shared_data) / "fifa-light-2026"
    if not (fifa / "boxes").is_dir():
        print(f"error: no real boxes under {fifa / 'boxes'} (give --shared-data DIR)", file=sys.stderr)
        return 2
    print("| boxes | heights measured | apparent height p25 / 50 / 75 (m) | median |dh|/h | median |d2 bottom|/h | w/h p50 (p25-p75) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    print(_row("real FIFA broadcast (16 clips)", *real_statistics(fifa)))
    for root in args.sim:
        print(_row(f"simulated: {root}", *simulated_statistics(root)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
