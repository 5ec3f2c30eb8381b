"""Seeded random processes shared by the simulator's modules (vectorised numpy).

Temporally correlated noise is an AR(1) (discretised Ornstein-Uhlenbeck) process along
axis 0, computed with a log-depth doubling scan instead of a Python loop over frames.
"""

from __future__ import annotations

import numpy as np


def ar1_filter(white: np.ndarray, rho: float) -> np.ndarray:
    """Run ``x_t = rho x_{t-1} + sqrt(1 - rho^2) w_t`` along axis 0 of ``white`` ``(T, *)``.

    ``x_0 = w_0`` so the process is stationary with the variance of ``w``. Linear recurrences
    compose, so the scan needs ``log2 T`` vectorised steps.
    """
    x = white.astype(np.float64, copy=True)
    x[1:] *= np.sqrt(max(1.0 - rho * rho, 0.0))
    T = x.shape[0]
    step, coef = 1, rho
    while step < T:
        x[step:] = x[step:] + coef * x[:-step]
        coef = coef * coef
        step *= 2
    return x


def ar1(rng: np.random.Generator, shape: tuple[int, ...], tau_frames: float, sd=1.0) -> np.ndarray:
    """A stationary AR(1) process of shape ``(T, *)`` with time constant ``tau_frames`` and sd ``sd``."""
    rho = float(np.exp(-1.0 / max(tau_frames, 1e-9)))
    return ar1_filter(rng.standard_normal(shape), rho) * sd


def smooth_noise(rng: np.random.Generator, shape: tuple[int, ...], tau_frames: float, sd=1.0) -> np.ndarray:
    """An AR(1) run twice (forward, then backward): smooth, differentiable-looking, stationary-ish."""
    rho = float(np.exp(-1.0 / max(tau_frames, 1e-9)))
    x = ar1_filter(rng.standard_normal(shape), rho)
    x = ar1_filter(x[::-1], rho)[::-1]
    return x / max(float(x.std()), 1e-12) * sd if x.size > 1 else x * sd


def episodes(rng: np.random.Generator, shape: tuple[int, ...], prob: np.ndarray | float,
             mean_len: float) -> np.ndarray:
    """Boolean ``(T, *)`` on/off episodes: on a fraction ~``prob`` of the time, mean run ``mean_len`` frames.

    Episodes start as a Bernoulli process and last a geometric number of frames; the
    on-frames are marked with a difference array and a cumulative sum (no loop over frames).
    ``prob`` broadcasts against ``shape[1:]``.
    """
    T = shape[0]
    p = np.clip(np.broadcast_to(np.asarray(prob, dtype=np.float64), shape[1:]), 0.0, 0.95)
    L = max(float(mean_len), 1.0)
    rate = p / (L * (1.0 - p))
    starts = rng.random(shape) < rate
    idx = np.nonzero(starts)
    lengths = rng.geometric(1.0 / L, size=idx[0].shape[0])
    diff = np.zeros((T + 1,) + shape[1:], dtype=np.int32)
    np.add.at(diff, idx, 1)
    ends = (np.minimum(idx[0] + lengths, T),) + idx[1:]
    np.add.at(diff, ends, -1)
    return np.cumsum(diff[:-1], axis=0) > 0


def norm_ppf(q: np.ndarray) -> np.ndarray:
    """Inverse of the standard normal CDF (Acklam's rational approximation, |err| < 1.2e-9)."""
    q = np.asarray(q, dtype=np.float64)
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
         1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
         6.680131188771972e01, -1.328068155288572e01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
         -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)
    lo, hi = 0.02425, 1 - 0.02425
    out = np.empty_like(q)
    m = (q >= lo) & (q <= hi)
    r = q[m] - 0.5
    s = r * r
    out[m] = ((((((a[0] * s + a[1]) * s + a[2]) * s + a[3]) * s + a[4]) * s + a[5]) * r /
              (((((b[0] * s + b[1]) * s + b[2]) * s + b[3]) * s + b[4]) * s + 1))
    for sel, sign, qq in ((q < lo, 1.0, q), (q > hi, -1.0, 1 - q)):
        if sel.any():
            u = np.sqrt(-2 * np.log(qq[sel]))
            out[sel] = sign * (((((c[0] * u + c[1]) * u + c[2]) * u + c[3]) * u + c[4]) * u + c[5]) / \
                ((((d[0] * u + d[1]) * u + d[2]) * u + d[3]) * u + 1)
    return out
