"""The procedural gait's hip: it moves up and down like a runner's, not by tens of centimetres a stride."""

from __future__ import annotations

import numpy as np
import pytest

from fieldsdk.core.joints import scale_bones
from fieldsdk.synth.config import MotionConfig
from fieldsdk.synth.motion import procedural_motion
from fieldsdk.synth.play import PlayState
from fieldsdk.synth.skeleton import place_in_world


def constant_run(speed: float, frames: int, legs: float | None = None, gait_knows_legs: bool = True):
    """One 1.8 m player running straight along x at ``speed`` m/s for ``frames`` frames at 50 fps: the
    procedural motion and its world joints ``(frames, 1, 25, 3)``. ``legs``: his legs that many times
    the anthropometric length (``scale_bones``), the gait solved for them unless ``gait_knows_legs`` is
    False."""
    pos = np.zeros((frames, 1, 2))
    pos[:, 0, 0] = np.arange(frames) * speed / 50
    vel = np.zeros((frames, 1, 2))
    vel[..., 0] = speed
    play = PlayState(pos=pos, vel=vel, ball=np.tile([[100.0, 0.0]], (frames, 1)), team=np.array([0]),
                     role=np.array([0]))
    h = np.array([1.8])
    f = None if legs is None else np.array([legs])
    m = procedural_motion(play, h, 50.0, MotionConfig(), np.random.default_rng(0),
                          leg_scale=f if gait_knows_legs else None)
    body = m.body_joints(h) if f is None else scale_bones(m.body_joints(h), f, np.ones(1), np.ones(1))
    J, _ = place_in_world(body, m.headings(), pos, m.clearance)
    return m, J


@pytest.mark.parametrize("speed", [3.5, 4.5, 6.0, 7.5])
def test_running_hip_moves_no_faster_than_a_runner(speed):
    """At a constant running speed the hip stays within 20 cm and moves up or down at under 3 m/s. (In the
    running flight both knees were bent ~80 deg and the swing path overshot the stance ends, so the leg was
    thrown to the arcsin's 72 deg limit: the hip, placed by the lowest joint, fell 27-37 cm in 5 frames
    every stride and jumped back at foot strike, up to 6-7 m/s.)"""
    m, J = constant_run(speed, 200)
    hip = ((J[:, 0, 9, 2] + J[:, 0, 12, 2]) / 2)[30:]                 # after the first strides
    assert hip.max() - hip.min() < 0.2
    assert np.abs(np.diff(hip)).max() * 50 < 3.0
