"""``fieldsdk adapt --method simulate``: label-free observation statistics, matching the simulator's
observation model to clips, fine-tuning on matched simulated clips, the weights' metadata."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from fieldsdk.cli import cli
from fieldsdk.core.errors import InputError
from fieldsdk.io.videojson import write_video_json
from fieldsdk.refiners.features import FeatureConfig, FeatureStats
from fieldsdk.refiners.model import ModelSpec, RefinerModel, TargetStats
from fieldsdk.refiners.weights import load_model, save_model
from fieldsdk.synth import SynthConfig, generate_sequence
from fieldsdk.synth.config import NoiseConfig
from fieldsdk.training.adaptation import adapt_refiner, read_adaptation
from fieldsdk.training.observation_stats import (GROUPS, STATISTICS, clip_statistics, observation_statistics,
                                                 statistics_with_errors)
from fieldsdk.training.simulated_adaptation import (SimulateConfig, adapt_by_simulation, match_observation_model,
                                                    noise_config)


def _clip(seed=0, frames=120, **noise):
    return generate_sequence(SynthConfig(frames=frames, noise=NoiseConfig(**noise)), seed=seed, name=f"c{seed}")


# -- statistics -------------------------------------------------------------------------------------
class TestObservationStatistics:
    def test_every_statistic_is_measured_and_grouped_once(self):
        s = clip_statistics(_clip())
        assert set(s) == set(STATISTICS) and len(STATISTICS) == len(set(STATISTICS))
        assert all(np.isfinite(v) for v in s.values()), s
        assert sorted(k for g in GROUPS.values() for k in g) == sorted(STATISTICS)

    def test_each_family_moves_its_own_statistics(self):
        base = clip_statistics(_clip(1))
        drift = clip_statistics(_clip(1, family2d="drift"))
        bone = clip_statistics(_clip(1, family3d="bone-bias"))
        padded = clip_statistics(_clip(1, box="padded"))
        clean = clip_statistics(generate_sequence(SynthConfig(frames=120, noise=NoiseConfig(enabled=False)), seed=1))
        assert clean["kp_feet_sf1"] < base["kp_feet_sf1"]          # noise shows at one frame
        assert drift["kp_feet_sf1"] < 0.7 * base["kp_feet_sf1"]    # drift: little white noise
        # (leg length over torso length: its sd holds the knees' bend as well, 0.054 with the mended gait)
        assert bone["p3_leg_torso_sd"] > 1.6 * base["p3_leg_torso_sd"] and bone["p3_sf1"] < base["p3_sf1"]
        assert padded["box_foot_gap"] > base["box_foot_gap"] + 0.05 and padded["box_width"] < base["box_width"]
        # the 2D statistics do not see the boxes (the simulator draws the boxes' errors last: the same 2D here)
        assert all(padded[k] == pytest.approx(base[k], rel=1e-9) for k in GROUPS["family2d"] if "body" not in k)

    def test_no_ground_truth_is_read(self):
        seq = _clip(2)
        a = clip_statistics(seq)
        b = clip_statistics(seq.model_copy(update={"joints_world_gt": None}))
        assert a == b

    def test_errors_need_two_clips(self):
        one = statistics_with_errors([_clip(3)])[1]
        two = statistics_with_errors([_clip(3), _clip(4)])[1]
        assert all(np.isnan(v) for v in one.values()) and all(np.isfinite(v) and v >= 0 for v in two.values())
        with pytest.raises(ValueError, match="at least one clip"):
            observation_statistics([])


# -- matching ---------------------------------------------------------------------------------------
FAST = SimulateConfig(strengths=[1.0], rounds=1, reference_clips=2, reference_frames=120, train_clips=1,
                      val_clips=1, frames=100, max_steps=4, eval_every=2, batch_size=8, min_player_frames=50,
                      max_distance=None)


def test_matching_finds_the_families_of_the_clips():
    seqs = [_clip(s, family2d="drift", box="padded") for s in (10, 11)]
    m = match_observation_model(seqs, FAST, progress=False, log=lambda s: None)
    assert m["match"]["family2d"]["family"] == "drift" and m["match"]["box"]["family"] == "padded"
    assert set(m["distances"]) == {"family2d", "family3d", "box", "body"}
    assert m["match"]["body"] == {"family": "own-proportions", "strength": 0.0}     # the simulator's one body
    d = m["distances"]["family2d"]
    assert d["drift@1"] == min(d.values()) and len(d) == 3


def test_matching_finds_players_of_their_own_proportions():
    """Clips whose players have their own limb proportions match the body with a spread, and the
    simulated clips then have it too; the default players (one body) match sd 0."""
    cfg = SynthConfig(frames=120)
    cfg.players.proportion_sd = 0.03
    own = [generate_sequence(cfg, seed=s, name=f"p{s}") for s in (30, 31)]
    fast = FAST.model_copy(update={"proportion_sds": [0.0, 0.03]})
    m = match_observation_model(own, fast, progress=False, log=lambda s: None)
    assert m["match"]["body"] == {"family": "own-proportions", "strength": 0.03}
    d = m["distances"]["body"]
    assert d["own-proportions@0.03"] < d["own-proportions@0"]
    assert m["matched_statistics"]["p3_leg_torso_sd"] > 1.5 * observation_statistics(
        [_clip(30), _clip(31)])["p3_leg_torso_sd"]
    one = match_observation_model([_clip(30), _clip(31)], fast, progress=False, log=lambda s: None)
    assert one["match"]["body"]["strength"] == 0.0


def test_noise_config_fixes_each_kind_to_its_match():
    nz = noise_config({"family2d": ("drift", 1.6), "family3d": ("bone-bias", 1.0), "box": ("padded", 0.6)}, 1.25)
    assert (nz.pool2d, nz.pool3d, nz.pool_box) == (["drift"], ["bone-bias"], ["padded"])
    assert nz.strength2d == pytest.approx((1.28, 2.0)) and nz.strength_box == pytest.approx((0.48, 0.75))


# -- adapting ---------------------------------------------------------------------------------------
def _tiny(tmp_path):
    feats = FeatureConfig()
    spec = ModelSpec(arch="tcn", net={"channels": 16, "blocks": 1, "head_hidden": 8, "dropout": 0.0},
                     features=feats, feature_stats=FeatureStats(mean=[0.0] * feats.size, std=[1.0] * feats.size),
                     target_stats=TargetStats(mean=[0.0, 0.0, 0.0], std=[0.05, 0.05, 0.2]))
    torch.manual_seed(0)
    return save_model(tmp_path / "tiny.safetensors", RefinerModel.create(spec))


def test_adapt_by_simulation_fine_tunes_on_matched_clips_and_guards(tmp_path):
    model = load_model(_tiny(tmp_path))
    seqs = [_clip(20, frames=100)]
    before = {k: v.clone() for k, v in model.net.state_dict().items()}
    out, summary = adapt_by_simulation(model, seqs, FAST.model_copy(update={"lr": 3e-3, "min_gain": 0.0}),
                                       progress=False, log=lambda s: None)
    assert summary["steps_run"] == 4 and [h[0] for h in summary["history"]] == [0, 2, 4]
    assert summary["val_best_cm"] == min(h[1] for h in summary["history"])
    assert all(torch.equal(before[k], v) for k, v in model.net.state_dict().items())    # the source is untouched
    changed = any(not torch.equal(before[k], v) for k, v in out.net.state_dict().items())
    assert changed is summary["adopted"] is (summary["best_step"] > 0)
    if summary["adopted"]:    # fine-tuned on the boxes inference maps (the default box_convention)
        assert out.spec.features.box_convention == "match" and model.spec.features.box_convention == "as-given"
    # an impossible gain keeps the source, with a message
    logs = []
    kept, s2 = adapt_by_simulation(model, seqs, FAST.model_copy(update={"min_gain": 1.0}), progress=False,
                                   log=logs.append)
    assert kept is model and not s2["adopted"] and any("source weights kept" in m for m in logs)


def test_refuses_clips_too_poorly_observed_to_measure(tmp_path):
    model = load_model(_tiny(tmp_path))
    with pytest.raises(InputError, match="player-frames are observed"):
        adapt_by_simulation(model, [_clip(21, frames=100)], FAST.model_copy(update={"min_player_frames": 10 ** 6}),
                            progress=False)
    with pytest.raises(InputError, match="clip has 30 frames; adapting by simulation needs at least 41"):
        adapt_by_simulation(model, [_clip(21, frames=30)], FAST.model_copy(update={"min_player_frames": 1}),
                            progress=False)


def test_cli_writes_weights_whose_metadata_records_the_match(tmp_path):
    weights = _tiny(tmp_path)
    video = write_video_json(_clip(22, frames=100), tmp_path / "clip.video.json")
    out = tmp_path / "adapted.safetensors"
    args = ["adapt", str(video), "--weights", str(weights), "--out", str(out), "--quiet", "--method", "simulate"]
    fast = ["--set", "strengths=[1.0]", "--set", "rounds=1", "--set", "reference_frames=100", "--set",
            "train_clips=1", "--set", "val_clips=1", "--set", "frames=100", "--set", "max_steps=2", "--set",
            "eval_every=1", "--set", "batch_size=8", "--set", "min_player_frames=50", "--set", "max_distance=null"]
    res = CliRunner().invoke(cli, args + fast)
    assert res.exit_code == 0, res.output
    meta = read_adaptation(out)
    assert meta["method"] == "simulate" and meta["clips"][0]["name"] == "c22"
    assert set(meta["match"]) == {"family2d", "family3d", "box", "body"} and meta["settings"]["max_steps"] == 2
    assert "matched observation model" in res.output and isinstance(meta["adopted"], bool)
    assert load_model(out).spec.arch == "tcn"
    res = CliRunner().invoke(cli, args + ["--set", "steps=3"])      # a label-free setting: named, not a traceback
    assert res.exit_code != 0 and "steps" in res.output and "Traceback" not in res.output
    summary = adapt_refiner(video, tmp_path / "b.safetensors", weights=weights, config=SimulateConfig(
        **{**FAST.model_dump(), "reference_frames": 100}), progress=False, log=lambda s: None)
    assert summary["method"] == "simulate"


def test_a_match_too_far_from_the_clips_keeps_the_source_without_fine_tuning(tmp_path):
    model = load_model(_tiny(tmp_path))
    logs = []
    kept, s = adapt_by_simulation(model, [_clip(23, frames=100)], FAST.model_copy(update={"max_distance": 1e-6}),
                                  progress=False, log=logs.append)
    assert kept is model and not s["adopted"] and s["steps_run"] == 0
    assert set(s["match_distance"]) == {"family2d", "family3d", "box", "body"}
    assert "no simulated observation model reproduces these clips" in s["guard"]
    assert any("source weights kept" in m and "max_distance=null" in m for m in logs)
    # and the way that does work on such clips, given some ground truth: a fine-tune with labels
    assert any("fieldsdk train LABELLED --config tcn_finetune --set init_weights=tcn" in m for m in logs)
    assert "reference_clips" not in s["guard"]           # one clip: the references covered its camera
    clips = [_clip(24 + i, frames=100) for i in range(3)]
    _, s3 = adapt_by_simulation(model, clips, FAST.model_copy(update={"max_distance": 1e-6}),
                                progress=False, log=lambda m: None)
    assert "the cameras of 2 of these 3 clips (--set reference_clips=3" in s3["guard"]
