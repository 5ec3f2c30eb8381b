"""Self-supervised adaptation: label-free terms on exact toy data, guards, refusal, metadata, the run."""

import hashlib

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from fieldsdk import InputError, Pipeline
from fieldsdk.cli import cli
from fieldsdk.core.joints import FOOT_JOINTS
from fieldsdk.io.videojson import write_video_json
from fieldsdk.refiners.features import FeatureConfig, FeatureStats
from fieldsdk.refiners.model import ModelSpec, RefinerModel, TargetStats
from fieldsdk.refiners.weights import load_model, save_model
from fieldsdk.synth.toy import toy_sequence
from fieldsdk.training import adaptation_losses as L
from fieldsdk.core import geometry as geo
from fieldsdk.training.adaptation import AdaptConfig, adapt, adapt_refiner, adoption_guard, read_adaptation
from fieldsdk.training.adaptation_data import box_ground_points, clip_digest, rest_feet

from refiner_data import noisy_toy


# -- a static, exact toy window: every label-free term is zero ------------------------------------
def _static_window(L_=12):
    """Frame 0 of the exact toy repeated: one window per player, tensors as a batch (B = players)."""
    seq = toy_sequence(frames=1, players=3, seed=1)
    o, c = seq.observations, seq.cameras
    gt_cam = np.einsum("ij,nkj->nki", c.R[0], seq.joints_world_gt[0]) + c.t[0]
    root = 0.5 * (gt_cam[:, 9] + gt_cam[:, 12])                                 # (N, 3)
    N = len(root)

    def rep(a):
        return torch.tensor(np.repeat(np.asarray(a)[:, None], L_, 1), dtype=torch.float32)

    b = {"root": rep(root), "pose3d": rep(gt_cam - root[:, None]), "kp2d": rep(o.keypoints_2d[0]),
         "jvalid": torch.ones(N, L_, 25, dtype=torch.bool), "mask": torch.ones(N, L_, dtype=torch.bool)}
    for k, v in (("K", c.K[0]), ("dist", c.dist[0]), ("R", c.R[0]), ("t", c.t[0])):
        b[k] = torch.tensor(np.broadcast_to(v, (N, L_) + v.shape).copy(), dtype=torch.float32)
    # the lowest foot joint of each side (toy heels/toes are on z = 0), at rest everywhere
    b["foot"] = torch.tensor([21, 24])[[1, 0]].expand(N, L_, 2).clone()       # right heel 24, left heel 21
    b["rest"] = torch.ones(N, L_, 2, dtype=torch.bool)
    return b


def _terms(b, root):
    return {
        "reprojection": float(L.reprojection(root, b["pose3d"], b["kp2d"], b["jvalid"], b["K"], b["dist"], b["mask"])),
        "smoothness": float(L.smoothness(L.to_world(root, b["R"], b["t"]), b["mask"], 50.0)),
        "contact": float(L.contact(root, b["pose3d"], b["foot"], b["rest"], b["R"], b["t"], b["mask"])),
    }


def test_label_free_terms_are_zero_on_exact_toy_data_and_grow_with_a_perturbation():
    b = _static_window()
    exact = _terms(b, b["root"])
    assert exact["reprojection"] < 1e-6 and exact["smoothness"] == 0 and exact["contact"] < 1e-6
    g = torch.Generator().manual_seed(0)
    # jitter of 10 cm per frame: every term grows (reprojection, acceleration far above 15 m/s^2, feet off z = 0)
    jitter = b["root"] + 0.1 * torch.randn(b["root"].shape, generator=g)
    noisy = _terms(b, jitter)
    assert all(noisy[k] > exact[k] + 0.05 for k in noisy), noisy
    # a constant 30 cm lift: smoothness stays 0 (no motion), reprojection and contact grow
    lifted = _terms(b, b["root"] + torch.tensor([0.0, -0.3, 0.0]))          # camera y is down: -y is up-ish
    assert lifted["smoothness"] == 0 and lifted["reprojection"] > 0.1 and lifted["contact"] > 0.5
    # a bigger perturbation costs more
    assert _terms(b, b["root"] + 0.3 * torch.randn(b["root"].shape, generator=g))["reprojection"] > \
        noisy["reprojection"]


def test_contact_penalises_sliding_and_smoothness_allows_what_players_do():
    b = _static_window()
    R, t = b["R"], b["t"]
    # walking at 5 m/s along the pitch x axis (camera axes: R @ (v, 0, 0)) makes the resting feet slide
    step = torch.einsum("...ij,j->...i", R, torch.tensor([0.1, 0.0, 0.0]))      # 10 cm per frame
    walk = b["root"] + step * torch.arange(b["root"].shape[1])[None, :, None]
    assert float(L.smoothness(L.to_world(walk, R, t), b["mask"], 50.0)) == 0.0   # 5 m/s, no acceleration
    assert float(L.contact(walk, b["pose3d"], b["foot"], b["rest"], R, t, b["mask"])) > 0.4
    # the same motion with feet not at rest costs nothing
    free = torch.zeros_like(b["rest"])
    assert float(L.contact(walk, b["pose3d"], b["foot"], free, R, t, b["mask"])) == 0.0
    # 15 m/s is faster than players run
    sprint = b["root"] + 3 * step * torch.arange(b["root"].shape[1])[None, :, None]
    assert float(L.smoothness(L.to_world(sprint, R, t), b["mask"], 50.0)) > 0.4


def test_window_consistency_and_trust_region():
    root = torch.zeros(2, 4, 3)
    flat = torch.tensor([[0, 1, 2, 3], [2, 3, 4, 5]])
    mask = torch.ones(2, 4, dtype=torch.bool)
    assert float(L.window_consistency(root, flat, mask)) == 0.0
    root[1, :2, 0] = 0.2                                           # the second window disagrees on frames 2, 3
    assert float(L.window_consistency(root, flat, mask)) == pytest.approx(1.0)   # 10 cm from the mean = 1 unit
    src = torch.zeros(2, 4, 3)
    assert float(L.trust_region(src + 0.29, src, mask, radius=0.6)) == 0.0      # within the radius: free
    assert float(L.trust_region(src + 1.0, src, mask, radius=0.3)) > 1.0
    p = [torch.ones(3)]
    assert float(L.l2_sp(p, [torch.zeros(3)])) == 3.0


def test_hips_only_reprojection_ignores_biased_bone_lengths():
    b = _static_window()
    long = b["pose3d"] * 1.1                                       # every bone 10 % too long
    args = (b["kp2d"], b["jvalid"], b["K"], b["dist"], b["mask"])
    full = float(L.reprojection(b["root"], long, *args))
    hips = float(L.reprojection(b["root"], long, *args, joints_used=L.HIPS))
    assert full > 0.05 and hips < 0.01 * full, (full, hips)
    # ...but the hips still see a wrong root
    moved = b["root"] + torch.tensor([0.3, 0.0, 0.0])
    assert float(L.reprojection(moved, long, *args, joints_used=L.HIPS)) > 0.05


def test_box_ground_point_lies_under_the_box_and_the_term_measures_horizontal_distance():
    seq = toy_sequence(frames=3, players=2, seed=2)
    q, ok = box_ground_points(seq)
    assert ok.all() and np.allclose(q[..., 2], 0.0, atol=1e-6)
    c, bx = seq.cameras, seq.observations.boxes
    cam = (torch.from_numpy(a).double() for a in (c.K, c.R, c.t, c.dist))
    uv = geo.project_world(torch.from_numpy(q).double(), *cam)
    np.testing.assert_allclose(uv.numpy(), np.stack((0.5 * (bx[..., 0] + bx[..., 2]), bx[..., 3]), -1), atol=1e-3)
    root_w = torch.tensor([[[1.0, 2.0, 0.9], [1.0, 2.0, 0.9]]])        # (B=1, L=2, 3) world
    R, t = torch.eye(3).expand(1, 2, 3, 3), torch.zeros(1, 2, 3)           # camera axes = pitch axes here
    m, gv = torch.ones(1, 2, dtype=torch.bool), torch.ones(1, 2, dtype=torch.bool)
    under = root_w * torch.tensor([1.0, 1.0, 0.0])
    assert float(L.box_ground(root_w, under, gv, R, t, m)) == 0.0            # height does not count
    assert float(L.box_ground(root_w, under + torch.tensor([0.3, 0.4, 0.0]), gv, R, t, m)) == pytest.approx(0.25)
    assert float(L.box_ground(root_w, under + 5.0, ~gv, R, t, m)) == 0.0     # no box point: no term


def test_adoption_guard_keeps_adapted_weights_only_after_a_large_fall_of_the_data_or_motion_term():
    src = {"step": 0, "reprojection": 0.20, "smoothness": 30.0}
    cfg = AdaptConfig()
    assert adoption_guard(src, {"step": 100, "reprojection": 0.15, "smoothness": 30.0}, cfg)[0]   # data -25 %
    assert adoption_guard(src, {"step": 100, "reprojection": 0.20, "smoothness": 25.5}, cfg)[0]   # motion -15 %
    kept, why = adoption_guard(src, {"step": 100, "reprojection": 0.19, "smoothness": 28.5}, cfg)  # -5 %, -5 %
    assert not kept
    assert "data term (reprojection) changed by -5.0% and the root-motion term by -5.0% at step 100" in why
    assert "neither fell by the 15% / 13% the guard requires" in why
    # the harmful adoption on the cross-family study's hardest set (G5 source): both terms -10.5 %, error +2.7 cm
    assert not adoption_guard(src, {"step": 300, "reprojection": 0.179, "smoothness": 26.85}, cfg)[0]
    assert "changed by +5.0%" in adoption_guard(src, {"step": 50, "reprojection": 0.21, "smoothness": 30.0}, cfg)[1]
    assert not adoption_guard(src, src, cfg)[0]                                            # the source scored best
    worse = {"step": 100, "reprojection": 0.21, "smoothness": 31.0}
    assert adoption_guard(src, worse, AdaptConfig(guard="none"))[0]


def test_rest_feet_finds_the_standing_feet_of_the_exact_toy():
    seq = toy_sequence(frames=30, players=2, seed=3)
    gt_cam = np.einsum("tij,tnkj->tnki", seq.cameras.R, seq.joints_world_gt) + seq.cameras.t[:, None, None]
    root = 0.5 * (gt_cam[..., 9, :] + gt_cam[..., 12, :])
    # the toy player glides (both feet move with the body): at rest only if slow enough
    joint, rest = rest_feet(seq, root, AdaptConfig(rest_speed=5.0))
    assert joint.shape == rest.shape == (30, 2, 2)
    assert set(np.unique(joint[..., 0])) <= {11, 22, 23, 24} and set(np.unique(joint[..., 1])) <= {14, 19, 20, 21}
    assert rest[2:-2].all() and not rest[:2].any()                 # speed needs ±2 frames
    _, rest_slow = rest_feet(seq, root, AdaptConfig(rest_speed=0.1))
    assert not rest_slow.any()


# -- a tiny model -----------------------------------------------------------------------------------
def _tiny(tmp_path, seed=0):
    feats = FeatureConfig()
    spec = ModelSpec(arch="tcn", net={"channels": 16, "blocks": 1, "head_hidden": 8, "dropout": 0.0},
                     features=feats, feature_stats=FeatureStats(mean=[0.0] * feats.size, std=[1.0] * feats.size),
                     target_stats=TargetStats(mean=[0.0, 0.0, 0.0], std=[0.05, 0.05, 0.2]))
    torch.manual_seed(seed)
    return save_model(tmp_path / "tiny.safetensors", RefinerModel.create(spec))


def _roots(model, seq):
    init = Pipeline(refiner="none").initializer_stage.initialize(seq)
    return model.refine(seq, init).root_cam


FAST = dict(steps=12, batch_size=8, chunk=2, eval_every=4, patience=100, min_player_frames=50, lr=3e-3, guard="none")


def test_trust_region_keeps_the_output_near_the_source(tmp_path):
    src = load_model(_tiny(tmp_path))
    seqs = [noisy_toy(s, frames=50, players=2, name=f"c{s}") for s in (0, 1)]
    # the last step (no early stopping by the criterion), a large rate: what the guard alone does
    fast = {**FAST, "lr": 3e-2, "select": "last", "eval_every": 12}
    free_cfg = AdaptConfig(**{**fast, "trust": 0.0, "l2sp": 0.0})
    held_cfg = AdaptConfig(**{**fast, "trust": 1e3, "trust_radius_m": 0.01, "l2sp": 0.0})
    free, s_free = adapt(src, seqs, free_cfg, progress=False, log=lambda m: None)
    held, _ = adapt(src, seqs, held_cfg, progress=False, log=lambda m: None)
    r0 = _roots(src, seqs[0])
    d_free = np.nanmax(np.linalg.norm(_roots(free, seqs[0]) - r0, axis=-1))
    d_held = np.nanmax(np.linalg.norm(_roots(held, seqs[0]) - r0, axis=-1))
    assert s_free["steps_run"] == 12
    assert d_held < 0.015 and d_free > 2 * d_held, (d_held, d_free)   # held within ~the 1 cm radius
    # the source model object is not changed by adaptation
    np.testing.assert_array_equal(_roots(src, seqs[0]), r0)


def test_the_guard_returns_the_source_weights_with_a_message_without_a_large_fall(tmp_path):
    src = load_model(_tiny(tmp_path))
    seqs = [noisy_toy(s, frames=50, players=2, name=f"c{s}") for s in (0, 1)]
    fast = {**FAST, "lr": 3e-2, "select": "last", "eval_every": 12}
    msgs = []
    guarded = AdaptConfig(**{**fast, "guard": "large-gain", "min_data_gain": 0.99, "min_motion_gain": 0.99})
    out, summary = adapt(src, seqs, guarded, progress=False, log=msgs.append)
    assert summary["adopted"] is False and "neither fell by the 99% / 99% the guard requires" in summary["guard"]
    assert any(m.startswith("adaptation NOT adopted") and "source weights are returned unchanged" in m for m in msgs)
    np.testing.assert_array_equal(_roots(out, seqs[0]), _roots(src, seqs[0]))
    assert out.spec == src.spec               # the source's spec too (its box convention is not rewritten)
    # the same run without the guard keeps the adapted weights
    kept, s2 = adapt(src, seqs, AdaptConfig(**fast), progress=False, log=lambda m: None)
    assert s2["adopted"] is True and s2["guard"].startswith("guard off")
    assert not np.allclose(_roots(kept, seqs[0]), _roots(src, seqs[0]), equal_nan=True)


def test_refuses_a_too_short_or_poorly_observed_clip(tmp_path):
    src = load_model(_tiny(tmp_path))
    with pytest.raises(InputError, match=r"short: clip has 20 frames; adaptation needs at least 41"):
        adapt(src, [toy_sequence(frames=20, players=3, name="short")], AdaptConfig(**FAST), progress=False)
    seq = noisy_toy(0, frames=60, players=3, name="dark")
    o = seq.observations
    jv = o.joint_valid.copy()
    seen = list(FOOT_JOINTS) + [8, 9, 12]                          # feet and hips only: 11 of 25 joints
    jv[..., [j for j in range(25) if j not in seen]] = False
    dark = seq.model_copy(update={"observations": o.model_copy(update={"joint_valid": jv})})
    with pytest.raises(InputError, match=r"dark: only 4[0-9].[0-9]% of the 2D joints are observed"):
        adapt(src, [dark], AdaptConfig(**FAST), progress=False)
    with pytest.raises(InputError, match=r"only \d+ player-frames have an initial root; .* at least 100000"):
        adapt(src, [seq], AdaptConfig(**{**FAST, "min_player_frames": 100000}), progress=False)


def test_adapted_weights_record_source_clips_and_settings_and_run(tmp_path):
    weights = _tiny(tmp_path)
    seqs = [noisy_toy(s, frames=60, players=3, name=f"clip{s}") for s in (0, 1)]
    video = write_video_json(seqs[0], tmp_path / "clip0.video.json")
    out = tmp_path / "adapted.safetensors"
    res = CliRunner().invoke(cli, ["adapt", str(video), "--refiner", "tcn", "--weights", str(weights),
                                   "--out", str(out), "--quiet", "--set", "steps=8", "--set", "eval_every=4",
                                   "--set", "min_player_frames=50", "--set", "lr=0.003", "--set", "batch_size=8"])
    assert res.exit_code == 0, res.output
    meta = read_adaptation(out)
    assert meta["source"] == {"path": str(weights), "sha256": hashlib.sha256(weights.read_bytes()).hexdigest()}
    loaded = Pipeline().load(video)
    assert meta["clips"] == [{"name": "clip0", "source": loaded.source, "sha256": clip_digest(loaded)}]
    assert meta["settings"]["steps"] == 8 and meta["settings"]["lr"] == 0.003
    assert meta["initializer"] == "ray-ground" and 0 <= meta["best_step"] <= 8
    assert isinstance(meta["adopted"], bool) and meta["guard"]
    assert ("the source weights unchanged" in res.output) is (not meta["adopted"])
    assert read_adaptation(weights) is None
    assert load_model(out).metadata["adaptation"] == meta and "adaptation" not in load_model(weights).metadata
    res = CliRunner().invoke(cli, ["refiners", "--weights", str(out)])
    assert res.exit_code == 0 and f"adapted (label-free) from {weights} on clip0" in res.output, res.output
    # installed (float16) they are still adapted weights, and say so
    installed = tmp_path / "installed.safetensors"
    assert CliRunner().invoke(cli, ["install-weights", str(out), str(installed)]).exit_code == 0
    assert read_adaptation(installed) == meta
    # ordinary weights: the run uses them
    npz = tmp_path / "poses.npz"
    res = CliRunner().invoke(cli, ["run", str(video), "--refiner", "tcn", "--refiner-opt", f"weights={out}",
                                   "--out", str(npz)])
    assert res.exit_code == 0, res.output
    with np.load(npz, allow_pickle=False) as z:
        roots = z["root_cam"]
    want = Pipeline(refiner="tcn", refiner_config={"weights": str(out)}).process(loaded)
    np.testing.assert_allclose(roots, want.root_cam, atol=1e-5)
    assert want.metadata["refiner"]["weights"] == str(out)


def test_python_api_matches_and_refusal_is_one_line_in_the_cli(tmp_path):
    weights = _tiny(tmp_path)
    video = write_video_json(toy_sequence(frames=20, players=3, name="short"), tmp_path / "short.video.json")
    res = CliRunner().invoke(cli, ["adapt", str(video), "--weights", str(weights), "--out", str(tmp_path / "a.safetensors"),
                                   "--quiet"])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == ["Error: short: clip has 20 frames; adaptation needs at least 41 "
                                               "(one window)"]
    with pytest.raises(InputError, match="sequence 'nope' not found"):
        adapt_refiner(video, tmp_path / "b.st", weights=weights, sequences=["nope"])
    res = CliRunner().invoke(cli, ["adapt", str(video), "--weights", str(weights), "--out", str(tmp_path / "a.txt")])
    assert res.exit_code == 1 and "expected a name ending in .safetensors" in res.output


def test_a_long_clip_is_read_only_where_its_segments_lie(tmp_path):
    """max_frames on a FIFA-layout clip: the segments read from disk equal the segments cut from the whole clip."""
    from fieldsdk.io.fifa import write_fifa_dir
    from fieldsdk.training.adaptation import load_sequences
    from fieldsdk.training.adaptation_data import sample_segments

    seq = noisy_toy(3, frames=900, players=3, name="long")
    write_fifa_dir(tmp_path / "fifa", [seq])
    cfg = AdaptConfig(max_frames=400, segment_frames=100)
    read = load_sequences(tmp_path / "fifa", None, cfg)
    whole = load_sequences(tmp_path / "fifa")
    assert len(whole) == 1 and whole[0].num_frames == 900
    cut = sample_segments(whole[0], cfg)
    assert [s.name for s in read] == [s.name for s in cut] == ["long@0", "long@266", "long@533", "long@800"]
    for a, b in zip(read, cut):
        assert a.num_frames == b.num_frames == 100
        np.testing.assert_array_equal(a.observations.keypoints_2d, b.observations.keypoints_2d)
        np.testing.assert_array_equal(a.observations.boxes, b.observations.boxes)
        np.testing.assert_array_equal(a.cameras.R, b.cameras.R)
        assert clip_digest(a) == clip_digest(b)
    assert len(load_sequences(tmp_path / "fifa", None, AdaptConfig(max_frames=900))) == 1      # short enough: whole


def test_a_match_is_adapted_on_segments_by_default_and_says_so(tmp_path):
    """The default max_frames keeps a 90-minute match's adaptation to ~50 segments (issue 12's time target)."""
    from fieldsdk.training.adaptation_data import segment_starts

    cfg = AdaptConfig()
    starts = segment_starts(270_000, cfg)
    assert cfg.max_frames == 12_500 and len(starts) == 50 and starts[0] == 0 and starts[-1] == 270_000 - 250
    assert segment_starts(12_500, cfg) is None and segment_starts(270_000, AdaptConfig(max_frames=None)) is None
    src = load_model(_tiny(tmp_path))
    msgs = []
    _, summary = adapt(src, [noisy_toy(0, frames=300, players=2, name="long"), noisy_toy(1, frames=80, players=2)],
                       AdaptConfig(**{**FAST, "max_frames": 120, "segment_frames": 60}), progress=False, log=msgs.append)
    assert any(m.startswith("1 clip(s) longer than max_frames=120 (long): adapting on 2 evenly spaced segments "
                            "of 60 frames; --set max_frames=null") for m in msgs), msgs


def test_adapts_on_the_boxes_inference_will_see_and_records_them(tmp_path):
    """``box_convention`` (default ``match``, as the refiners' option): the clips' boxes are mapped
    before adapting as they will be at inference, and the adapted weights record it."""
    from fieldsdk.refiners.box_convention import matched_sequence
    from fieldsdk.training.adaptation_data import prepare_clips

    src = load_model(_tiny(tmp_path))
    assert src.spec.features.box_convention == "as-given"
    seqs = [noisy_toy(s, frames=50, players=2, name=f"c{s}") for s in (0, 1)]
    last = {**FAST, "steps": 4, "select": "last"}       # adopted: a source kept is kept as it was
    cfg = AdaptConfig(**last)
    matched, summary = adapt(src, seqs, cfg, progress=False, log=lambda m: None)
    given, _ = adapt(src, seqs, AdaptConfig(**{**last, "box_convention": "as-given"}),
                     progress=False, log=lambda m: None)
    auto, _ = adapt(src, seqs, AdaptConfig(**{**last, "box_convention": "auto"}),
                    progress=False, log=lambda m: None)
    assert summary["adopted"]
    assert matched.spec.features.box_convention == "match"
    assert given.spec.features.box_convention == auto.spec.features.box_convention == "as-given"
    init = Pipeline(refiner="none").initializer_stage
    clip = noisy_toy(5, frames=120, players=3, name="long")          # enough player-frames to measure
    moved = matched_sequence(clip)
    assert not np.array_equal(moved.observations.boxes, clip.observations.boxes, equal_nan=True)
    a = prepare_clips(matched, [clip], init, cfg).arrays["x"]
    b = prepare_clips(given, [moved], init, cfg).arrays["x"]
    c = prepare_clips(given, [clip], init, cfg).arrays["x"]
    np.testing.assert_array_equal(a.numpy(), b.numpy())
    assert not np.array_equal(a.numpy(), c.numpy())


def test_adapts_after_the_initializer_settings_the_source_was_trained_with(tmp_path):
    src = load_model(_tiny(tmp_path))
    src.spec = src.spec.model_copy(update={"initializer_config": {"foot": "pose"}})
    seqs = [noisy_toy(s, frames=50, players=2, name=f"c{s}") for s in (0, 1)]
    cfg = AdaptConfig(**{**FAST, "steps": 2, "eval_every": 2})
    _, followed = adapt(src, seqs, cfg, progress=False, log=lambda m: None)
    assert followed["initializer_config"]["foot"] == "pose"
    _, given = adapt(src, seqs, cfg, initializer_config={"foot": "image"}, progress=False, log=lambda m: None)
    assert given["initializer_config"]["foot"] == "image"
