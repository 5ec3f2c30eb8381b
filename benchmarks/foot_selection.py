"""How much of geometry's depth bias is the choice of the foot: the lowest noisy 2D keypoint, or the foot the 3D pose puts lowest.

    python benchmarks/foot_selection.py SET [SET ...] [--smoother rts] [--boot 500]

``ray-ground`` (the paper's rule) casts the ray through the foot keypoint lowest *in the
image*: the maximum of up to eight noisy ``v``. A maximum of noisy values sits below the
true one, by more the noisier they are, so the ray meets the pitch nearer the camera and the
root comes out too near — a bias that depends on the 2D detector's noise, which a learned
residual then learns to undo for the detector it was trained on. The other rule here picks
the foot joint from the relative 3D pose instead: its offsets from the root turned into
pitch axes by the camera's rotation (``R^T``), the lowest of the valid feet; the ray then goes
through that joint's 2D keypoint (no maximum over noisy values). Every other step is the
same (:func:`fieldsdk.initializers.ray_ground.ray_ground_sequence` on the observations with
the other feet flagged invalid). Geometry only, no refiner: the shipped refiners were
trained on the first rule's roots. Simulator data unless the clips are your own.
"""

from __future__ import annotations

import argparse

import numpy as np

from fieldsdk import Pipeline
from fieldsdk.core.data import Observations, Sequence
from fieldsdk.core.joints import FOOT_JOINTS
from fieldsdk.evaluation.evaluator import difference, evaluate_pipeline, load_sequences, summarize

FEET = np.asarray(FOOT_JOINTS)


def lowest_foot_in_3d(seq: Sequence) -> np.ndarray:
    """``(T, N)`` the BODY_25 foot joint lowest above the pitch by the relative 3D pose (the first foot
    where none is valid): each foot's offset from the root in camera axes is turned into pitch axes
    with ``R^T`` and the one with the least height (pitch ``z``, up where the camera is) wins."""
    o, cam = seq.observations, seq.cameras
    height = np.einsum("ti,tnki->tnk", cam.R[:, :, 2], o.pose_3d[:, :, FEET])    # (R^T p)_z per foot
    centre_z = -np.einsum("ti,ti->t", cam.R[:, :, 2], cam.t)                    # camera centre's pitch z
    up = np.sign(np.median(centre_z)) or 1.0
    h = np.where(o.joint_valid[:, :, FEET], up * height, np.inf)
    return FEET[np.argmin(np.nan_to_num(h, nan=np.inf), axis=-1)]


def with_foot_in_3d(seq: Sequence) -> Sequence:
    """``seq`` with only :func:`lowest_foot_in_3d`'s foot flagged valid among the feet (other joints kept)."""
    o = seq.observations
    pick = lowest_foot_in_3d(seq)
    valid = o.joint_valid.copy()
    others = FEET[None, None, :] != pick[..., None]
    valid[:, :, FEET] &= ~others
    obs = Observations.model_construct(boxes=o.boxes, keypoints_2d=o.keypoints_2d, pose_3d=o.pose_3d,
                                       joint_valid=valid, invalid=o.invalid)
    return seq.model_copy(update={"observations": obs})


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sets", nargs="+", help="FIFA-layout sets with ground truth")
    ap.add_argument("--smoother", default="none", help="smoother after the geometry (default none)")
    ap.add_argument("--boot", type=int, default=500, help="bootstrap resamples")
    args = ap.parse_args(argv)
    pipe = Pipeline(initializer="ray-ground", refiner="none", smoother=args.smoother)
    print(f"ray-ground, smoother {args.smoother}; cm [95 % interval, sequence bootstrap; differences paired]\n")
    print("| set | root error, lowest in 2D (the paper's) | lowest in 3D | 3D − 2D "
          "| depth bias, 2D | depth bias, 3D |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for path in args.sets:
        seqs = load_sequences(path)
        a = evaluate_pipeline(seqs, pipe, label="2D")
        b = evaluate_pipeline([with_foot_in_3d(s) for s in seqs], pipe, label="3D")
        sa, sb = summarize(a, n_boot=args.boot), summarize(b, n_boot=args.boot)
        d = difference(a, b, n_boot=args.boot)
        cell = lambda s, k: s["metrics"][k].format(2, "cm")          # noqa: E731
        print(f"| {path} | {cell(sa, 'root')} | {cell(sb, 'root')} | {d['root'].format(2, 'cm')} "
              f"| {cell(sa, 'depth_bias')} | {cell(sb, 'depth_bias')} |", flush=True)


if __name__ == "__main__":
    main()
