"""Evaluation metrics on hand-made cases with known answers, and `fieldsdk evaluate` against `fieldsdk run`."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from fieldsdk.cli import cli
from fieldsdk.core.errors import InputError
from fieldsdk.core.validity import Invalid
from fieldsdk.evaluation import evaluator as ev
from fieldsdk.evaluation import tables
from fieldsdk.evaluation.coverage import sequence_coverage
from fieldsdk.evaluation.covariates import sequence_covariates
from fieldsdk.evaluation.intervals import cluster_bootstrap_ratio, paired_ratio_difference
from fieldsdk.evaluation.metrics import ray_components, to_camera
from fieldsdk.evaluation.sequence_metrics import sequence_errors
from fieldsdk.evaluation.temporal import temporal_errors
from fieldsdk.core.joints import root_of
from fieldsdk.io.fifa import write_fifa_dir
from fieldsdk.io.videojson import write_video_json
from fieldsdk.result import Result
from fieldsdk.synth.toy import toy_sequence


def _pooled(num_den):
    num, den = num_den
    return num[den > 0].sum() / den.sum()


def _result_from_world(seq, joints_world, invalid=None) -> Result:
    """A Result whose world joints are ``joints_world``, root_cam consistent with them."""
    c = seq.cameras
    root_cam = to_camera(root_of(joints_world), c.R, c.t)
    code = np.zeros(joints_world.shape[:2], dtype=np.uint8) if invalid is None else invalid
    valid = code == 0
    jw = np.where(valid[..., None, None], joints_world, np.nan)
    rc = np.where(valid[..., None], root_cam, np.nan)
    return Result(sequence=seq.name, fps=seq.fps, joints_world=jw.astype(np.float64), root_cam=rc,
                  root_init_cam=rc, valid=valid, invalid_reason=code)


@pytest.fixture(scope="module")
def toy():
    return toy_sequence(frames=12, players=3, seed=1)


def test_pure_translation_gives_that_root_error_and_zero_local_mpjpe(toy):
    shift = np.array([0.3, 0.4, 0.0])                      # |shift| = 0.5 m
    res = _result_from_world(toy, toy.joints_world_gt + shift)
    e = sequence_errors(res, toy)
    assert _pooled(e["root"]) == pytest.approx(50.0, abs=1e-9)
    assert _pooled(e["world_mpjpe"]) == pytest.approx(50.0, abs=1e-9)
    assert _pooled(e["camera_mpjpe"]) == pytest.approx(50.0, abs=1e-6)
    assert _pooled(e["local_mpjpe"]) == pytest.approx(0.0, abs=1e-9)
    assert _pooled(e["fifa_global"]) == pytest.approx(0.5, abs=1e-9)
    assert _pooled(e["fifa_local"]) == pytest.approx(0.0, abs=1e-9)
    assert _pooled(e["fifa_score"]) == pytest.approx(0.5, abs=1e-9)
    # a constant offset moves no root between frames: no velocity or acceleration error
    assert _pooled(e["velocity"]) == pytest.approx(0.0, abs=1e-6)
    assert _pooled(e["acceleration"]) == pytest.approx(0.0, abs=1e-6)
    # depth and lateral split the same 50 cm
    depth, lateral = _pooled(e["depth"]), _pooled(e["lateral"])
    assert e["depth"][0].shape == (12, 3)
    assert np.allclose(np.hypot(e["depth"][0], e["lateral"][0]), 50.0)
    assert 0 < depth < 50 and 0 < lateral < 50


def test_ray_components_split_along_and_across_the_ray():
    ray = np.array([[0.0, 0.0, 10.0]])
    comp = ray_components(np.array([[0.1, -0.2, 0.5]]), ray)
    assert comp["depth"][0] == pytest.approx(0.5)           # + = too far
    assert comp["h"][0] == pytest.approx(0.1)               # image right
    assert comp["v"][0] == pytest.approx(-0.2)              # image down


def test_constant_velocity_track_has_zero_acceleration_error():
    T = 10
    t = np.arange(T)[:, None, None] / 50.0
    gt = np.zeros((T, 1, 3)) + t * np.array([2.0, 1.0, 0.0])           # 2.236 m/s
    pred = gt + t * np.array([0.5, 0.0, 0.0]) + np.array([1.0, 1.0, 0.0])  # other constant velocity, offset
    (vn, vd), (an, ad) = temporal_errors(pred, gt, 50.0)
    assert vd[1:].all() and not vd[0].any()
    assert np.allclose(vn[1:], 50.0)                         # 0.5 m/s = 50 cm/s velocity error
    assert ad[1:-1].all() and not ad[0].any() and not ad[-1].any()
    assert np.allclose(an[1:-1], 0.0, atol=1e-9)


def test_velocity_and_acceleration_only_over_consecutive_valid_frames():
    T = 6
    gt = np.zeros((T, 1, 3))
    pred = gt.copy()
    pred[:, 0, 0] = [0.0, 0.0, 9.0, 0.0, 0.0, 0.02]    # frame 2 will be invalid (its 9 m jump must not count)
    pred[2] = np.nan
    (vn, vd), (an, ad) = temporal_errors(pred, gt, 50.0)
    assert vd[:, 0].tolist() == [0, 1, 0, 0, 1, 1]       # pairs (0,1), (3,4), (4,5)
    assert ad[:, 0].tolist() == [0, 0, 0, 0, 1, 0]       # only the triple (3,4,5)
    assert vn[5, 0] == pytest.approx(100.0)              # 0.02 m in 1/50 s = 1 m/s
    assert an[4, 0] == pytest.approx(0.02 * 2500)        # second difference at frame 4
    assert np.nansum(vn) == pytest.approx(100.0)


def test_coverage_counts_each_excluded_player_frame_by_reason(toy):
    code = np.zeros((12, 3), dtype=np.uint8)
    code[0, 0] = Invalid.NO_FOOT
    code[1, :2] = Invalid.BEHIND_CAMERA
    res = _result_from_world(toy, toy.joints_world_gt, invalid=code)
    gt = toy.joints_world_gt.copy()
    gt[5, 2] = np.nan                                     # one player-frame without ground truth
    cov = sequence_coverage(res, gt)
    assert cov.ground_truth == 35 and cov.predicted == 33 and cov.evaluated == 32
    assert cov.excluded == {"NO_FOOT": 1, "BEHIND_CAMERA": 2}
    assert cov.predicted_without_ground_truth == 1
    assert cov.ground_truth == cov.evaluated + sum(cov.excluded.values())


def test_coverage_counts_the_joints_a_prediction_lacks_which_the_per_joint_means_leave_out(toy):
    """A joint missing from the prediction (none in the relative pose) is not scored by World MPJPE: the
    mean is over the joints present, so the count of those left out must be reported, not dropped."""
    jw = toy.joints_world_gt + np.array([0.1, 0.0, 0.0])
    jw[3, 0, 4] += np.array([5.0, 0.0, 0.0])            # one far-off wrist ...
    res = _result_from_world(toy, jw)
    res.joints_world[3, 0, 4] = np.nan                    # ... that the prediction then lacks
    res.joints_world[7, 2, [0, 15, 16]] = np.nan          # and a head
    e = sequence_errors(res, toy)
    assert _pooled(e["world_mpjpe"]) == pytest.approx(10.0)    # the missing joints are not penalised
    cov = sequence_coverage(res, toy.joints_world_gt)
    assert cov.evaluated == 36
    assert cov.joints_ground_truth == 36 * 25 and cov.joints_evaluated == 36 * 25 - 4
    assert cov.joints_evaluated == e["world_mpjpe"][1].sum()
    both = cov + cov
    assert (both.joints_ground_truth, both.joints_evaluated) == (2 * 900, 2 * 896)
    assert cov.as_dict()["joints_evaluated"] == 896
    assert "per-joint metrics over 896 of 900 true joints (99.6 %; the prediction lacks the rest)" in cov.describe()


def test_a_track_that_starts_after_frame_0_has_a_speed_and_a_regime_at_its_first_frame(toy):
    """Frame 0 took its successor's speed; a track entering later (or after a gap) got none at its first
    frame, so that player-frame fell out of the speed bins and the regime table without a count."""
    gt = toy.joints_world_gt.copy()
    gt[:3, 0] = np.nan                                    # player 0 enters at frame 3
    gt[6, 1] = np.nan                                     # player 1 leaves for one frame
    seq = toy.model_copy(update={"joints_world_gt": gt})
    cov = sequence_covariates(_result_from_world(seq, np.nan_to_num(gt, nan=0.0)), seq)
    for f, p in ((3, 0), (7, 1), (0, 2)):
        assert np.isfinite(cov["speed"][f, p]) and cov["regime"][f, p] >= 0
        assert cov["speed"][f, p] == pytest.approx(cov["speed"][f + 1, p])
    has_gt = np.isfinite(root_of(gt)).all(-1)
    assert (cov["regime"][has_gt] >= 0).all() and (cov["regime"][~has_gt] == -1).all()


def test_ratio_bootstrap_is_the_pooled_mean_and_identical_methods_differ_by_zero():
    rng = np.random.default_rng(0)
    clusters = np.repeat(np.arange(8), 50)
    den = rng.integers(1, 25, clusters.size).astype(float)
    num = den * rng.normal(10, 2, clusters.size)
    iv = cluster_bootstrap_ratio(num, den, clusters)
    assert iv.estimate == pytest.approx(num.sum() / den.sum())
    assert iv.low < iv.estimate < iv.high
    d = paired_ratio_difference(num, den, num.copy(), den.copy(), clusters)
    assert d.estimate == 0 and d.low <= 0 <= d.high


def test_identical_methods_evaluate_to_an_interval_around_zero(toy):
    seq2 = toy_sequence(frames=12, players=3, seed=2, name="toy2")
    pairs = []
    for i, s in enumerate((toy, seq2)):
        pairs.append((_result_from_world(s, s.joints_world_gt + np.array([0.1 * (i + 1), 0, 0])), s))
    a, b = ev.collect(pairs, "a"), ev.collect(pairs, "b")
    rep = ev.compare_methods([a, b], n_boot=200)
    for iv in rep.differences[0]["metrics"].values():
        assert iv.low <= 0 <= iv.high
    root = rep.summaries[0]["metrics"]["root"]
    # two sequences (10 and 20 cm): the plain percentile interval was their range [10, 20]; expanded for
    # two clusters (t with one degree of freedom) it is much wider, symmetric about the estimate, and an
    # error's is bounded below by 0 (it would reach -31 cm)
    assert root.estimate == pytest.approx(15.0) and root.low == 0.0 and root.high > 20.0
    assert root.high - root.estimate > root.estimate
    text = tables.format_table(rep)
    assert "b − a" in text and "root error (cm)" in text and "2 sequences" in text
    assert "kind,method,metric" in tables.format_csv(rep)
    assert json.loads(tables.format_json(rep))["differences"][0]["b"] == "b"


_SUMMARY = re.compile(r"(\w+): \d+ frames, .*?; ([\d,]+) evaluated against ground truth.*?: "
                      r"root error ([\d.]+) cm, World MPJPE ([\d.]+) cm")


def test_evaluate_pred_agrees_with_the_run_summary(tmp_path):
    """`fieldsdk evaluate --pred` on the files `fieldsdk run` wrote prints the same numbers."""
    runner = CliRunner()
    seqs = [toy_sequence(frames=45, players=4, seed=s, name=f"clip{s}") for s in (3, 4)]
    # a little noise on the relative poses so the numbers are not trivial
    noisy = []
    for i, s in enumerate(seqs):
        o = s.observations
        rng = np.random.default_rng(i)
        kp = o.keypoints_2d + rng.normal(0, 2.0, o.keypoints_2d.shape)
        noisy.append(s.model_copy(update={"observations": o.model_copy(update={"keypoints_2d": kp})}))
    data = tmp_path / "fifa"
    write_fifa_dir(data, noisy)
    run = runner.invoke(cli, ["run", str(data), "--out", str(tmp_path / "poses")])
    assert run.exit_code == 0, run.output
    printed = {m[0]: (m[2], m[3], int(m[1].replace(",", ""))) for m in _SUMMARY.findall(run.output)}
    assert len(printed) == 2
    for name, (root, mpjpe, n) in printed.items():
        out = runner.invoke(cli, ["evaluate", str(data), "--pred", str(tmp_path / "poses"), "-s", name,
                                  "--format", "json", "--n-boot", "50", "-q"])
        assert out.exit_code == 0, out.output
        doc = json.loads(out.output)["methods"][0]
        assert f"{doc['metrics']['root']['estimate']:.2f}" == root
        assert f"{doc['metrics']['world_mpjpe']['estimate']:.2f}" == mpjpe
        assert doc["coverage"]["evaluated"] == n
    # one result file, video.json data
    video = write_video_json(noisy[0], tmp_path / "clip3.video.json")
    assert runner.invoke(cli, ["run", str(video), "--out", str(tmp_path / "one.npz")]).exit_code == 0
    out = runner.invoke(cli, ["evaluate", str(video), "--pred", str(tmp_path / "one.npz"), "--format", "csv",
                              "--out", str(tmp_path / "e.csv"), "-q"])
    assert out.exit_code == 0, out.output
    rows = (tmp_path / "e.csv").read_text().splitlines()
    root_row = next(r for r in rows if r.startswith("value,") and ",root,cm," in r)
    assert f"{float(root_row.split(',')[4]):.2f}" == printed["clip3"][0]


def test_evaluate_errors_are_one_line(tmp_path):
    runner = CliRunner()
    s = toy_sequence(frames=45, players=2, seed=5, name="a")
    data = write_video_json(s, tmp_path / "a.video.json")
    out = runner.invoke(cli, ["evaluate", str(data)])
    assert out.exit_code == 1 and "nothing to evaluate" in out.output
    other = write_video_json(toy_sequence(frames=45, players=2, seed=5, name="b"), tmp_path / "b.video.json")
    assert runner.invoke(cli, ["run", str(other), "--out", str(tmp_path / "b.npz")]).exit_code == 0
    out = runner.invoke(cli, ["evaluate", str(data), "--pred", str(tmp_path / "b.npz")])
    assert out.exit_code == 1 and "no prediction for sequence 'a'" in out.output
    assert len(out.output.strip().splitlines()) == 1


class TestModelRow:
    def test_parse_label_refiner_weights_and_options(self):
        from fieldsdk.evaluation.study import ModelRow

        assert ModelRow.parse("tcn") == ModelRow("tcn", "tcn")
        assert ModelRow.parse("paper=tcn:paper") == ModelRow("paper", "tcn", "paper")
        row = ModelRow.parse("fast=tcn:w.safetensors@windowing=full,mirror=false,batch_size=64")
        assert (row.label, row.refiner, row.weights) == ("fast", "tcn", "w.safetensors")
        assert row.config({"mirror": True, "device": "cpu"}) == {
            "mirror": False, "device": "cpu", "windowing": "full", "batch_size": 64, "weights": "w.safetensors"}
        assert ModelRow.parse("tcn@mirror=true").label == "tcn"
        assert ModelRow.parse("none").config({"mirror": True}) == {}
        with pytest.raises(InputError, match="expected KEY=VALUE after '@'"):
            ModelRow.parse("tcn@mirror")

    def test_two_settings_of_one_refiner_compared_paired_in_one_call(self, tmp_path):
        """`fieldsdk evaluate -r tcn -r plain=tcn@mirror=false`: both rows, a paired difference."""
        data = write_video_json(toy_sequence(frames=45, players=3, seed=2, name="a"), tmp_path / "a.video.json")
        out = CliRunner().invoke(cli, ["evaluate", str(data), "-r", "tcn", "-r", "plain=tcn@mirror=false",
                                       "--format", "json", "--n-boot", "20", "-q"])
        assert out.exit_code == 0, out.output
        doc = json.loads(out.output)
        assert [m["label"] for m in doc["methods"]] == ["tcn", "plain"] and len(doc["differences"]) == 1
        a, b = (m["metrics"]["root"]["estimate"] for m in doc["methods"])
        assert a != b


def test_a_pose_missing_a_hip_keeps_its_root_but_is_not_scored_and_is_counted_as_such(toy):
    """The pose is centred on MidHip where a hip is missing: Result.root_world is that joint, finite; the
    metrics score the skeleton's hip midpoint as the challenge does, so the frame is excluded as HIP_MISSING."""
    from fieldsdk.pipeline import Pipeline

    o = toy.observations
    pose = o.pose_3d.copy()
    pose[4, 1, 9] = np.nan                                # frame 4, player 1: the right hip not lifted
    seq = toy.model_copy(update={"observations": o.model_copy(update={"pose_3d": pose, "joint_valid": None})})
    seq = type(toy).model_validate(seq.model_dump())
    res = Pipeline(refiner="none", smoother="none").run(seq)
    assert res.valid[4, 1] and np.isfinite(res.root_world[4, 1]).all()
    assert not np.isfinite(root_of(res.joints_world)[4, 1]).all()
    np.testing.assert_allclose(res.root_world[4, 0], root_of(res.joints_world)[4, 0], atol=1e-5)
    cov = sequence_coverage(res, seq.joints_world_gt)
    assert cov.excluded.get("HIP_MISSING") == 1
    s = res.summary()
    assert s["valid_hip_missing"] == 1 and "1 valid but not scored: a hip missing in the relative pose" in \
        res.format_summary()


def test_a_clip_without_players_runs_to_an_empty_result(tmp_path, toy):
    o = toy.observations
    empty = toy.model_copy(update={
        "observations": type(o)(boxes=o.boxes[:, :0], keypoints_2d=o.keypoints_2d[:, :0], pose_3d=o.pose_3d[:, :0]),
        "joints_world_gt": toy.joints_world_gt[:, :0], "player_ids": []})
    path = write_video_json(empty, tmp_path / "empty.video.json")
    for args in (["-r", "none"], ["-r", "tcn"], ["-r", "mlp"], ["-i", "box-height"], ["-i", "contact-aware"]):
        res = CliRunner().invoke(cli, ["run", str(path), *args, "--out", str(tmp_path / "o.npz")])
        assert res.exit_code == 0, res.output
        assert "0 player-frames present" in res.output and "nan" not in res.output


def test_evaluate_reads_data_with_the_pose_source_options(tmp_path):
    """A FIFA-layout clip without a recorded frame rate read at the rate given (--pose-source-opt fps=25): the
    smoother's model is the clip's, so the rts row differs from the default 50 fps reading."""
    runner = CliRunner()
    s = toy_sequence(frames=60, players=2, seed=6, name="a")
    o = s.observations
    kp = o.keypoints_2d + np.random.default_rng(6).normal(0, 2.0, o.keypoints_2d.shape)
    s = s.model_copy(update={"observations": o.model_copy(update={"keypoints_2d": kp})})
    data = tmp_path / "fifa"
    write_fifa_dir(data, [s])
    cam = data / "cameras" / "a.npz"
    with np.load(cam) as z:
        kept = {k: z[k] for k in z.files if k != "fps"}
    np.savez(cam, **kept)
    base = ["evaluate", str(data), "-r", "none", "--format", "json", "--n-boot", "20", "-q"]
    at50 = runner.invoke(cli, base)
    at25 = runner.invoke(cli, base + ["--pose-source-opt", "fps=25"])
    assert at50.exit_code == 0 and at25.exit_code == 0, at50.output + at25.output
    bad = runner.invoke(cli, base + ["--pose-source-opt", "fsp=25"])
    assert bad.exit_code == 1 and "config field 'fsp' (did you mean 'fps'?)" in bad.output
    r50 = json.loads(at50.output)["methods"][0]["metrics"]["root"]["estimate"]
    r25 = json.loads(at25.output)["methods"][0]["metrics"]["root"]["estimate"]
    assert r50 != r25


def test_a_row_names_shipped_weights_by_variant_and_duplicate_labels_fail_before_any_work(tmp_path, monkeypatch):
    from fieldsdk.evaluation.study import ModelRow

    assert ModelRow.parse("p=tcn:paper").config() == {"variant": "paper"}          # as study --model reads it
    assert ModelRow.parse("w=tcn:some/file.safetensors").config() == {"weights": "some/file.safetensors"}
    calls = []
    monkeypatch.setattr(ev, "load_sequences", lambda *a, **k: calls.append(a) or [])
    with pytest.raises(InputError, match="two methods share a label \\(a\\)"):
        ev.evaluate_all(tmp_path, rows=[ModelRow("a", "none"), ModelRow("a", "none")])
    with pytest.raises(Exception, match="nope.safetensors"):
        ev.evaluate_all(tmp_path, rows=[ModelRow("a", "none"), ModelRow("b", "tcn", "nope.safetensors")])
    assert calls == []                                      # refused before the data were read


def test_the_footer_counts_the_sequences_that_were_scored(toy):
    seq2 = toy_sequence(frames=12, players=3, seed=2, name="toy2")
    blind = seq2.model_copy(update={"joints_world_gt": np.full_like(seq2.joints_world_gt, np.nan)})
    pairs = [(_result_from_world(s, s.joints_world_gt if s is not blind else seq2.joints_world_gt), s)
             for s in (toy, blind)]
    rep = ev.compare_methods([ev.collect(pairs, "a")], n_boot=50)
    assert rep.summaries[0]["sequences"] == 2 and rep.summaries[0]["sequences_scored"] == 1
    assert "1 sequence (1 more without a player-frame to score)" in tables.format_table(rep)


def test_evaluate_smoother_option_follows_every_refiner_row(tmp_path):
    """`fieldsdk evaluate --smoother none` scores the refiner's own output; the default is run's (rts); a
    misspelt smoother or smoother field fails naming what exists."""
    data = write_video_json(toy_sequence(frames=60, players=2, seed=3, name="a"), tmp_path / "a.video.json")
    runner = CliRunner()
    base = ["evaluate", str(data), "-r", "none", "--format", "json", "--n-boot", "20", "-q"]
    default, raw = runner.invoke(cli, base), runner.invoke(cli, base + ["--smoother", "none"])
    assert default.exit_code == 0 and raw.exit_code == 0, default.output + raw.output
    est = [json.loads(o.output)["methods"][0]["metrics"]["root"]["estimate"] for o in (default, raw)]
    assert est[0] != est[1]
    bad = runner.invoke(cli, base + ["--smoother", "rtss"])
    assert bad.exit_code == 1 and "rts" in bad.output and "Traceback" not in bad.output
    opt = runner.invoke(cli, base + ["--smoother-opt", "q_horizontl=1"])
    assert opt.exit_code == 1 and "q_horizontal" in opt.output, opt.output
