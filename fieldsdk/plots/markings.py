"""The pitch markings of the world frame as 3D polylines (z = 0), for drawing in any view.

Origin at the pitch centre, x along the length, y across, metres (IFAB dimensions:
penalty area 16.5 m x 40.32 m, goal area 5.5 m x 18.32 m, centre circle r = 9.15 m,
penalty spot at 11 m, penalty arc r = 9.15 m).
"""

from __future__ import annotations

import numpy as np

from ._common import PITCH_LENGTH, PITCH_WIDTH


def _segment(a, b, step: float) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    return a + s * (b - a)


def _polyline(points, step: float) -> np.ndarray:
    pts = [np.asarray(p, float) for p in points]
    parts = [_segment(a, b, step)[:-1] for a, b in zip(pts[:-1], pts[1:])]
    return np.concatenate(parts + [pts[-1][None]])


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, step: float) -> np.ndarray:
    n = max(int(np.ceil(abs(a1 - a0) * r / step)), 8)
    a = np.linspace(a0, a1, n + 1)
    return np.stack((cx + r * np.cos(a), cy + r * np.sin(a)), -1)


def pitch_polylines(length: float = PITCH_LENGTH, width: float = PITCH_WIDTH,
                    step: float = 0.5) -> list[np.ndarray]:
    """The markings as polylines, each ``(P, 3)`` world points at z = 0 spaced ``<= step`` metres.

    Dense sampling lets a projection through a distorted camera bend the lines correctly.
    """
    L, W = length / 2, width / 2
    lines2d = [
        _polyline([(-L, -W), (L, -W), (L, W), (-L, W), (-L, -W)], step),   # touch and goal lines
        _polyline([(0, -W), (0, W)], step),                                   # halfway line
        _arc(0, 0, 9.15, 0, 2 * np.pi, step),                                # centre circle
    ]
    for s in (-1.0, 1.0):                                                    # s = +1: the +x end
        x0 = s * L
        pa, ga = 20.16, 9.16
        lines2d.append(_polyline([(x0, -pa), (x0 - s * 16.5, -pa), (x0 - s * 16.5, pa), (x0, pa)], step))
        lines2d.append(_polyline([(x0, -ga), (x0 - s * 5.5, -ga), (x0 - s * 5.5, ga), (x0, ga)], step))
        # penalty arc: the part of the r = 9.15 m circle round the spot outside the penalty area
        spot = x0 - s * 11.0
        half = np.arccos(5.5 / 9.15)
        centre_angle = np.pi if s > 0 else 0.0
        lines2d.append(_arc(spot, 0, 9.15, centre_angle - half, centre_angle + half, step))
    return [np.concatenate((p, np.zeros((len(p), 1))), axis=1) for p in lines2d]


def pitch_points(length: float = PITCH_LENGTH, width: float = PITCH_WIDTH, step: float = 0.5) -> np.ndarray:
    """All marking points ``(P, 3)`` (NaN rows separate the polylines, so one ``plot`` call draws them)."""
    sep = np.full((1, 3), np.nan)
    parts = []
    for p in pitch_polylines(length, width, step):
        parts += [p, sep]
    return np.concatenate(parts[:-1])
