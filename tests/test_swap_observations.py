"""benchmarks/swap_observations.py: the mixtures take each kind from the set asked, and it runs."""

import numpy as np

from bench_module import load_benchmark
from fieldsdk.synth.toy import toy_sequence
from refiner_data import write_data_root

mod = load_benchmark("swap_observations")


def test_mix_takes_each_kind_from_the_set_asked_and_only_frames_both_observe():
    a, b = toy_sequence(frames=6, players=3, seed=1), toy_sequence(frames=6, players=3, seed=2)
    boxes = np.array(a.observations.boxes)
    boxes[2, 1] = np.nan                                   # the held-out set misses player 1 in frame 2
    kp, p3 = np.array(a.observations.keypoints_2d), np.array(a.observations.pose_3d)
    kp[2, 1] = np.nan
    p3[2, 1] = np.nan
    a = a.model_copy(update={"observations": a.observations.model_copy(
        update={"boxes": boxes, "keypoints_2d": kp, "pose_3d": p3})})
    m = mod.mix(a, b, (True, False, True))
    o = m.observations
    ok = np.ones((6, 3), bool)
    ok[2, 1] = False
    np.testing.assert_array_equal(o.keypoints_2d[ok], a.observations.keypoints_2d[ok])
    np.testing.assert_array_equal(o.boxes[ok], a.observations.boxes[ok])
    np.testing.assert_allclose(o.pose_3d[ok], b.observations.pose_3d[ok], atol=1e-12)
    assert not o.present[2, 1] and o.present[ok].all()
    assert m.joints_world_gt is b.joints_world_gt or np.array_equal(m.joints_world_gt, b.joints_world_gt,
                                                                   equal_nan=True)


def test_a_set_against_itself_gives_one_error_in_every_row(tmp_path, capsys):
    root = write_data_root(tmp_path / "data", sizes=(("test", 2),))
    mod.main([str(root / "test"), str(root / "test"), "--model", "g=none", "--boot", "20"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| twin") or
            line.startswith("| held out")]
    assert len(rows) == 8 and len({r.rsplit("|", 2)[1] for r in rows}) == 1
