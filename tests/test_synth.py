"""The broadcast simulator: physics, camera maths, determinism, loading and running the output."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from fieldsdk.core import geometry as geo
from fieldsdk.cli import cli
from fieldsdk.io.fifa import read_sequence, sequence_names
from fieldsdk.io.videojson import read_video_json
from fieldsdk.core.joints import BONES, FOOT_JOINTS, foot_clearance
from fieldsdk.pipeline import Pipeline
from fieldsdk.core.pitch import pitch_points
from fieldsdk.synth import SynthConfig, generate_dataset, generate_sequence, simulate
from fieldsdk.synth.processes import ar1_filter, episodes, norm_ppf


@pytest.fixture(scope="module")
def clip():
    cfg = SynthConfig(frames=400)
    cfg.players.jump_rate_per_min = 6.0          # many jumps so airborne episodes surely occur
    return simulate(cfg, seed=3, name="t")


@pytest.fixture(scope="module")
def clean_clip():
    cfg = SynthConfig(frames=120)
    cfg.noise.enabled = False
    return simulate(cfg, seed=5, name="clean")


def _present_gt(clip):
    gt = clip.sequence.joints_world_gt
    p = clip.sequence.observations.present
    return gt, p


def test_bone_lengths_constant_per_player(clip):
    gt, p = _present_gt(clip)
    for child, parent in BONES:
        L = np.linalg.norm(gt[:, :, child] - gt[:, :, parent], axis=-1)     # (T, N)
        L = np.where(p, L, np.nan)
        spread = np.nanmax(L, axis=0) - np.nanmin(L, axis=0)
        assert np.nanmax(spread) < 1e-9, (child, parent, np.nanmax(spread))


def test_no_ground_penetration_and_stance_contact(clip):
    gt, p = _present_gt(clip)
    assert gt[p][..., 2].min() > -1e-9                     # nothing below the pitch
    foot_low = foot_clearance(gt)
    stance = p & ~clip.airborne
    assert stance.sum() > 1000
    assert np.abs(foot_low[stance]).max() < 1e-9          # the stance foot touches the ground
    assert (foot_low[p & clip.airborne] > 0).all()


def test_airborne_episodes(clip):
    p = clip.sequence.observations.present
    cl = clip.clearance[p]
    # jumps lift both feet by tens of centimetres, up to ~0.5 m, for a small share of frames
    assert 0.001 < (cl > 0.10).mean() < 0.2
    assert 0.25 < cl.max() <= 0.55
    # running flight phases: small clearances while running
    running = p & (clip.activity >= 3) & ~clip.jumping
    if running.any():
        assert (clip.clearance[running] > 0.005).mean() > 0.05


def _flight_fits(clip):
    """``(g, max residual)`` of a parabola fitted to the hip height over each jump's flight (>= 8 frames)."""
    gt = clip.sequence.joints_world_gt
    hip = (gt[:, :, 9, 2] + gt[:, :, 12, 2]) / 2
    fps = clip.sequence.fps
    fits = []
    for n in range(hip.shape[1]):
        idx = np.nonzero(clip.jumping[:, n] & clip.airborne[:, n] & np.isfinite(hip[:, n]))[0]
        for run in np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1):
            if len(run) >= 8:
                c = np.polyfit(run / fps, hip[run, n], 2)
                fits.append((-2 * c[0], np.abs(hip[run, n] - np.polyval(c, run / fps)).max()))
    return np.array(fits)


def _flight_hip_speed(clip):
    """Vertical hip speeds ``|dz/dt|`` from the frame before each jump's take-off to the one after its landing."""
    gt = clip.sequence.joints_world_gt
    hip = (gt[:, :, 9, 2] + gt[:, :, 12, 2]) / 2
    vz = np.abs(np.diff(hip, axis=0)) * clip.sequence.fps
    fly = np.zeros_like(clip.jumping)
    for n in range(fly.shape[1]):          # airborne runs of a jump that rise over 10 cm (not a running stride)
        idx = np.nonzero(clip.jumping[:, n] & clip.airborne[:, n])[0]
        for run in np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1):
            if len(run) and clip.clearance[run, n].max() > 0.1:
                fly[run, n] = True
    return vz[fly[1:] | fly[:-1]]


def test_overlapping_jumps_do_not_start_in_mid_air(clip):
    """A jump whose episode overlaps the player's previous one is left out, not begun in its middle
    (a jump's tail painted after an earlier jump lifted the hip 0.66 m in one frame, 33 m/s)."""
    vz = _flight_hip_speed(clip)
    assert np.isfinite(vz).sum() > 100
    assert np.nanmax(vz) < 20.0


def test_jump_take_off_and_landing_are_continuous(clip):
    """Into and out of the flight the hip moves no faster than a 0.5 m jump's take-off (3.1 m/s): the
    legs stretch from the crouch to the flight's tuck before take-off (they changed in one frame at
    take-off and at landing, the hip 25 cm in a frame, 12 m/s)."""
    vz = _flight_hip_speed(clip)
    assert np.isfinite(vz).sum() > 100
    assert np.nanmax(vz) < 3.5


def test_jump_flight_falls_at_g(clip):
    """The hip in a jump's flight is a parabola of g = 9.81 (it fell at up to 10.2 m/s^2: the flight
    ran over the episode's exact length while its frames were that length rounded down)."""
    fits = _flight_fits(clip)
    assert len(fits) >= 3
    np.testing.assert_allclose(fits[:, 0], 9.81, atol=0.02)
    assert fits[:, 1].max() < 1e-3


def test_anthropometry_and_speed(clip):
    assert ((clip.heights >= 1.65) & (clip.heights <= 1.95)).all()
    gt = clip.sequence.joints_world_gt
    v = np.linalg.norm(np.diff(gt[:, :, 8, :2], axis=0), axis=-1) * 50
    assert np.nanmax(v) < 10.0


def test_ground_truth_reprojects_onto_clean_keypoints(clean_clip):
    """The simulator's numpy projection agrees with fieldsdk.core.geometry (kornia) to < 1e-6 px."""
    s = clean_clip.sequence
    c = s.cameras
    T, N = s.observations.shape
    X = torch.from_numpy(np.nan_to_num(s.joints_world_gt).reshape(T, N * 25, 3))
    uv = geo.project_world(X, *(torch.from_numpy(a) for a in (c.K, c.R, c.t, c.dist))).numpy()
    uv = uv.reshape(T, N, 25, 2)
    p = s.observations.present
    err = np.abs(uv - clean_clip.keypoints_clean)[p]
    assert err.max() < 1e-6
    # and the (noise-free) observations are those keypoints wherever valid
    jv = s.observations.joint_valid
    assert np.abs(s.observations.keypoints_2d[jv] - clean_clip.keypoints_clean[jv]).max() < 1e-9


def test_clean_ray_ground_is_near_exact_in_stance(clean_clip):
    from fieldsdk.synth.report import ray_ground_errors

    e = ray_ground_errors(clean_clip)
    stance = clean_clip.sequence.observations.present & (clean_clip.clearance < 1e-9)
    ok = stance & np.isfinite(e)
    # exact pose and keypoints: the error left is the lowest image joint not being the one on the ground
    assert np.median(e[ok]) < 0.05


def test_camera_statistics(clip):
    c = clip.true_cameras
    C = c.centers[0]
    assert 11.0 <= C[2] <= 20.0 and 65.0 <= -C[1] <= 90.0
    f = c.K[:, 0, 0]
    assert f.min() >= 2400 and f.max() <= 7100 and f.std() > 0
    assert (c.dist[:, 0] > 0.05).all() and (c.dist[:, 0] < 1.0).all()
    assert np.allclose(c.centers, C)                       # the camera pans and tilts about a fixed centre
    assert np.abs(np.diff(c.R, axis=0)).max() > 0           # and it does pan


def test_determinism_per_seed():
    cfg = SynthConfig(frames=60)
    a, b = generate_sequence(cfg, seed=11, name="a"), generate_sequence(cfg, seed=11, name="a")
    for x, y in ((a.observations.keypoints_2d, b.observations.keypoints_2d),
                 (a.observations.pose_3d, b.observations.pose_3d), (a.cameras.R, b.cameras.R),
                 (a.joints_world_gt, b.joints_world_gt), (a.observations.boxes, b.observations.boxes)):
        np.testing.assert_array_equal(x, y)
    c = generate_sequence(cfg, seed=12, name="a")
    assert not np.array_equal(np.nan_to_num(a.cameras.K), np.nan_to_num(c.cameras.K))


def test_noise_settings_do_not_change_the_motion():
    cfg = SynthConfig(frames=60)
    cfg2 = cfg.model_copy(deep=True)
    cfg2.noise.kp_sigma_rel = 0.05
    a, b = simulate(cfg, seed=2), simulate(cfg2, seed=2)
    np.testing.assert_array_equal(a.sequence.joints_world_gt, b.sequence.joints_world_gt)
    assert not np.allclose(np.nan_to_num(a.sequence.observations.keypoints_2d),
                           np.nan_to_num(b.sequence.observations.keypoints_2d))


def test_jump_variety_changes_only_the_jumps(clip):
    cfg = SynthConfig(frames=400)
    cfg.players.jump_rate_per_min = 6.0
    cfg.motion.jump_variety = 1.0
    var = simulate(cfg, seed=3, name="t")                          # the clip fixture, every jump its own style
    a, b = clip.sequence.joints_world_gt, var.sequence.joints_world_gt
    near = clip.jumping | var.jumping
    for _ in range(3):                                              # the episodes' blend ramps
        near = near | np.roll(near, 1, 0) | np.roll(near, -1, 0)
    np.testing.assert_array_equal(a[~near], b[~near])
    np.testing.assert_array_equal(clip.sequence.cameras.K, var.sequence.cameras.K)
    jumped = clip.jumping & var.jumping & clip.sequence.observations.present
    assert jumped.sum() > 50
    rel_a = a - a[:, :, :1]                                         # pose relative to joint 0
    rel_b = b - b[:, :, :1]
    d = np.linalg.norm(rel_a - rel_b, axis=-1).max(-1)[jumped]
    assert np.nanmean(d) > 0.1                                      # poses differ in the jumps
    # still jumps: the lowest foot leaves the ground by tens of centimetres, never below it
    cl = var.clearance[var.sequence.observations.present]
    assert 0.25 < cl.max() <= 0.55 and cl.min() >= -1e-9
    assert (foot_clearance(b)[var.sequence.observations.present] > -0.01).all()
    with pytest.raises(ValueError):
        SynthConfig.model_validate({"motion": {"jump_variety": 1.5}})


def test_noise_model_magnitudes(clip):
    o = clip.sequence.observations
    jv = o.joint_valid
    mpjpe = np.linalg.norm(o.pose_3d - clip.pose_clean, axis=-1)[jv].mean()
    assert 0.05 < mpjpe < 0.11                              # paper: 7.7 cm
    feet = list(FOOT_JOINTS)
    p = o.present
    assert (1 - jv[p][:, feet].mean()) > (1 - jv[p][:, [1, 2, 5]].mean())   # feet go missing more often


def test_dataset_splits_are_rig_disjoint_and_load(tmp_path):
    man = generate_dataset(tmp_path / "d", n_sequences=6, frames=40, seed=1, split=True,
                           progress=False, video_json=True)
    rigs = {k: set(v["rigs"]) for k, v in man["splits"].items()}
    assert set(rigs) == {"train", "val", "test"}
    assert not (rigs["train"] & rigs["val"]) and not (rigs["train"] & rigs["test"]) and not (rigs["val"] & rigs["test"])
    assert json.loads((tmp_path / "d" / "synth_manifest.json").read_text())["simulated"] is True
    test_dir = tmp_path / "d" / "test"
    names = sequence_names(test_dir)
    seq = read_sequence(test_dir, names[0])
    assert seq.joints_world_gt is not None and seq.cameras.R.shape[0] == 40
    assert seq.pitch_points is not None and len(seq.pitch_points) > 500
    video = read_video_json(test_dir / "video" / f"{names[0]}.video.json")
    np.testing.assert_allclose(video.cameras.K, seq.cameras.K)
    result = Pipeline(initializer="ray-ground", refiner="none").run(test_dir, names[0])
    assert np.isfinite(result.summary()["metrics"]["root_error_cm"])


def test_cli_synth_then_run(tmp_path):
    runner = CliRunner()
    out = tmp_path / "s"
    r = runner.invoke(cli, ["synth", "--out", str(out), "--sequences", "1", "--frames", "30", "--seed", "0",
                            "-q", "--set", "players.players=10", "--report"])
    assert r.exit_code == 0, r.output
    assert "Local MPJPE" in r.output and (out / "report" / "synth_report.txt").is_file()
    r = runner.invoke(cli, ["run", str(out), "--out", str(tmp_path / "p.npz"), "-q"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "p.npz").is_file()
    r = runner.invoke(cli, ["synth", "--out", str(out), "--set", "noise.kp_sigma_rel=-1", "-q"])
    assert r.exit_code == 1 and "kp_sigma_rel" in r.output


def test_pitch_points_are_on_the_markings():
    p = pitch_points()
    assert 600 < len(p) < 900 and np.all(p[:, 2] == 0)
    assert np.isclose(np.abs(p[:, 0]).max(), 52.45) and np.isclose(np.abs(p[:, 1]).max(), 33.95)
    r = np.hypot(p[:, 0], p[:, 1])
    assert (np.abs(r - 9.15) < 1e-3).sum() > 40            # the centre circle


def test_processes():
    rng = np.random.default_rng(0)
    w = rng.standard_normal((64, 3))
    ref = w.copy()
    ref[1:] *= np.sqrt(1 - 0.9 ** 2)
    for t in range(1, 64):
        ref[t] += 0.9 * ref[t - 1]
    np.testing.assert_allclose(ar1_filter(w, 0.9), ref, atol=1e-12)
    e = episodes(rng, (20000, 2), np.array([0.05, 0.2]), 6.0)
    assert np.allclose(e.mean(0), [0.05, 0.2], atol=0.04)
    q = np.array([0.001, 0.025, 0.5, 0.8413447460685429, 0.975, 0.999])
    np.testing.assert_allclose(norm_ppf(q), [-3.090232306, -1.959963985, 0.0, 1.0, 1.959963985, 3.090232306],
                               atol=1e-8)


def test_calibration_noise_perturbs_only_the_published_cameras():
    cfg = SynthConfig(frames=50)
    cfg.noise.calib_focal_sd_rel, cfg.noise.calib_rot_sd_deg, cfg.noise.calib_pos_sd_m = 0.02, 0.1, 0.5
    noisy = simulate(cfg, seed=8)
    clean = simulate(SynthConfig(frames=50), seed=8)
    np.testing.assert_allclose(noisy.true_cameras.K, clean.true_cameras.K)
    rel = noisy.sequence.cameras.K[:, 0, 0] / noisy.true_cameras.K[:, 0, 0]
    assert 0.001 < np.abs(rel - 1).max() < 0.1
    dC = np.linalg.norm(noisy.sequence.cameras.centers - noisy.true_cameras.centers, axis=1)
    assert 0.01 < dC.max() < 3.0


def test_report_table_and_pictures(tmp_path, clip):
    pytest.importorskip("matplotlib")
    from fieldsdk.synth.report import ReportAccumulator

    acc = ReportAccumulator()
    acc.add(clip, "test")
    s = acc.stats()
    assert 3 < s["local_mpjpe"] < 12 and s["rg_split"] == "test"
    assert s["rg_bins"][-1][0] > s["rg_bins"][0][0]          # higher above the ground, larger error
    table = acc.table()
    assert "66/83/95/111/136" in table and "ray-ground" in table
    pics = acc.pictures(tmp_path)
    from fieldsdk.synth.pictures import draw_gait

    pics.append(draw_gait(tmp_path / "gait.png", speeds=(3.0,)))
    assert all(p.is_file() and p.stat().st_size > 10_000 for p in pics)


def test_demo_sequence_is_a_simulated_clip():
    from fieldsdk.demo import demo_sequence

    seq = demo_sequence(frames=40)
    assert seq.num_frames == 40 and seq.num_players >= 5 and "synth" in seq.source


def test_cli_bad_inputs_give_one_clear_line(tmp_path):
    runner = CliRunner()
    empty = tmp_path / "empty"
    empty.mkdir()
    for args, words in ((["--set", "players.players=2"], "players.players"),
                        (["--cameras", str(empty)], "no camera files"),
                        (["--motions", str(empty)], "humanoid3d_walk.txt"),
                        (["--set", "noise.nope=1"], "noise.nope")):
        r = runner.invoke(cli, ["synth", "--out", str(tmp_path / "o"), "-n", "1", "-f", "20", "-q", *args])
        assert r.exit_code == 1, (args, r.output)
        assert words in r.output and "Traceback" not in r.output


def test_short_clips_keep_their_tracks():
    seq = generate_sequence(SynthConfig(frames=12), seed=0)
    assert seq.num_players > 5


def _stance_slip(J, clearance):
    """Median speed (m/s, 50 fps) of player 0's lowest foot joint while it stays the lowest and on the
    pitch, and how many frame pairs that median is over."""
    feet = list(FOOT_JOINTS)
    j = np.argmin(J[:, 0, feet, 2], axis=1)
    t = np.arange(len(J) - 1)
    same = (j[:-1] == j[1:]) & (clearance[:-1, 0] == 0) & (clearance[1:, 0] == 0)
    a = J[t, 0, np.array(feet)[j[:-1]], :2]
    b = J[t + 1, 0, np.array(feet)[j[:-1]], :2]
    return float(np.median(np.linalg.norm(b - a, axis=-1)[same]) * 50), int(same.sum())


@pytest.mark.parametrize("speed", [1.5, 3.5, 6.0, 9.0])
def test_stance_foot_does_not_slide(speed):
    """At constant speed the contact point stays put on the pitch; runs have flight phases."""
    from test_synth_gait import constant_run

    m, J = constant_run(speed, 150)
    slip, frames = _stance_slip(J, m.clearance)
    assert frames > 40 and slip < 0.05
    assert ((m.clearance[:, 0] > 0).mean() > 0.1) == (speed > 3.0)


def test_cli_config_file(tmp_path):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"players": {"players": 8, "referee": False}, "noise": {"enabled": False}}))
    out = tmp_path / "c"
    r = CliRunner().invoke(cli, ["synth", "--out", str(out), "-n", "1", "-f", "30", "-q", "--config", str(cfg)])
    assert r.exit_code == 0, r.output
    seq = read_sequence(out, sequence_names(out)[0])
    assert seq.num_players <= 8 and "REF" not in (seq.player_ids or [])
    man = json.loads((out / "synth_manifest.json").read_text())
    assert man["config"]["noise"]["enabled"] is False and man["frames"] == 30
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    r = CliRunner().invoke(cli, ["synth", "--out", str(out), "-q", "--config", str(bad)])
    assert r.exit_code == 1 and "bad.json" in r.output


def test_synth_refuses_to_write_another_data_set_into_a_directory_that_holds_one(tmp_path):
    from click.testing import CliRunner

    from fieldsdk.cli import cli

    out = tmp_path / "s"
    args = ["synth", "--out", str(out), "-n", "2", "-f", "8", "--clips-per-rig", "1", "-q"]
    assert CliRunner().invoke(cli, args).exit_code == 0
    assert CliRunner().invoke(cli, args).exit_code == 0                     # the same settings again: fine
    res = CliRunner().invoke(cli, args[:-1] + ["--seed", "9", "-q"])
    assert res.exit_code == 1 and "holds another simulated data set (made with seed 0; different seed now)" in res.output
    assert "Traceback" not in res.output
    # another rig plan (not a setting of the simulator's config) is another data set too
    res = CliRunner().invoke(cli, args[:-2] + ["2", "-q"])
    assert res.exit_code == 1 and "different clips_per_rig now" in res.output
    # data no manifest describes (another tool's, an older run's): refused, not overwritten
    import shutil
    other = tmp_path / "other"
    shutil.copytree(out, other)
    (other / "synth_manifest.json").unlink()
    res = CliRunner().invoke(cli, ["synth", "--out", str(other), "-n", "1", "-f", "8", "-q"])
    assert res.exit_code == 1 and "holds data (sequences.txt, cameras" in res.output
    # an interrupted run of other settings: its marker says so
    from fieldsdk.synth.dataset import PARTIAL_MANIFEST
    half = tmp_path / "half"
    half.mkdir()
    (half / PARTIAL_MANIFEST).write_text((out / "synth_manifest.json").read_text())
    res = CliRunner().invoke(cli, ["synth", "--out", str(half), "-n", "2", "-f", "8", "--clips-per-rig", "1",
                                   "--seed", "9", "-q"])
    assert res.exit_code == 1 and "holds another unfinished simulated data set" in res.output
    assert CliRunner().invoke(cli, args[:2] + [str(half)] + args[3:]).exit_code == 0      # the same: completed
    assert not (half / PARTIAL_MANIFEST).exists() and (half / "synth_manifest.json").is_file()


def test_another_image_size_keeps_the_lens_and_the_principal_point_centred():
    """--set camera.image_size=[1280,720] kept 1920 x 1080's principal point (about (970, 505), three
    quarters across a 1280-wide image: nothing warns where a camera file records its size) and focal
    lengths; the pixel settings left unset now follow the size, the lens (distortion) stays the same."""

    full = simulate(SynthConfig(frames=60), seed=1).sequence
    cfg = SynthConfig.model_validate({"frames": 60, "camera": {"image_size": [1280, 720]}})
    small = simulate(cfg, seed=1).sequence
    np.testing.assert_allclose(small.cameras.K[:, :2], full.cameras.K[:, :2] * 2 / 3, rtol=1e-9)
    np.testing.assert_allclose(small.cameras.dist, full.cameras.dist, rtol=1e-9)
    assert small.cameras.image_size == (1280, 720)
    given = SynthConfig.model_validate({"camera": {"image_size": [1280, 720], "principal_x": [600, 680]}})
    assert given.camera.principal_x == (600, 680) and given.camera.principal_y == (470 * 2 / 3, 540 * 2 / 3)
    again = SynthConfig.model_validate(cfg.model_dump())
    assert again.camera == cfg.camera                        # a saved config is not scaled twice


def test_the_frames_help_names_the_frame_rate_setting():
    """--frames said '(50 fps)' whatever --set fps=N made the clips."""
    out = CliRunner().invoke(cli, ["synth", "--help"], terminal_width=200).output
    assert "(50 fps)" not in out and "--set fps=N" in out


class TestScaleBones:
    def test_identity_and_lengths(self, clip):
        from fieldsdk.core.joints import ARM_BONES, LEG_BONES, scale_bones
        gt = np.nan_to_num(clip.sequence.joints_world_gt[:50])
        N = gt.shape[1]
        np.testing.assert_allclose(scale_bones(gt, np.ones(N), np.ones(N), np.ones(N)), gt, atol=1e-12)
        legs, arms, trunk = np.linspace(0.9, 1.1, N), np.linspace(1.1, 0.95, N), np.full(N, 1.02)
        out = scale_bones(gt, legs, arms, trunk)
        np.testing.assert_allclose(out[..., 8, :], gt[..., 8, :])            # the root stays
        for c, p in BONES:
            f = legs if (c, p) in LEG_BONES else arms if (c, p) in ARM_BONES else trunk
            a, b = gt[..., c, :] - gt[..., p, :], out[..., c, :] - out[..., p, :]
            np.testing.assert_allclose(b, f[:, None] * a, atol=1e-12)        # direction kept, length scaled


def test_players_own_proportions():
    """``players.proportion_sd``: each player keeps his own limb lengths; nothing else moves."""
    cfg = SynthConfig(frames=150)
    cfg2 = cfg.model_copy(deep=True)
    cfg2.players.proportion_sd = 0.03
    a, b = simulate(cfg, seed=4), simulate(cfg2, seed=4)
    np.testing.assert_array_equal(a.sequence.cameras.K, b.sequence.cameras.K)
    p = a.sequence.observations.present & b.sequence.observations.present
    ga, gb = a.sequence.joints_world_gt, b.sequence.joints_world_gt

    def leg_over_trunk(g):
        L = lambda c, q: np.linalg.norm(g[:, :, c] - g[:, :, q], axis=-1)   # noqa: E731
        return np.where(p, (L(10, 9) + L(11, 10)) / L(1, 8), np.nan)

    ra, rb = leg_over_trunk(ga), leg_over_trunk(gb)
    assert np.nanmax(np.nanstd(ra, axis=0)) < 1e-9 and np.nanmax(np.nanstd(rb, axis=0)) < 1e-9   # constant per player
    assert np.nanstd(np.nanmean(ra, axis=0)) < 1e-9                            # the default: one body
    assert 0.03 < np.nanstd(np.nanmean(rb, axis=0)) < 0.15                     # sd 0.03 of legs and of trunk
    # the same play: the roots move the same way over the pitch
    np.testing.assert_allclose(ga[p][:, 8, :2], gb[p][:, 8, :2], atol=1e-9)
    # still on the pitch, the stance foot touching it
    assert gb[p][..., 2].min() > -1e-9
    stance = p & ~b.airborne
    assert np.abs(foot_clearance(gb)[stance]).max() < 1e-9


def test_own_proportions_keep_the_stance_foot_still():
    """Legs 6 % longer than the anthropometric fractions: the gait solves for them, so the
    stance foot stays put; scaling the legs of a gait solved for the others makes it slide."""
    from test_synth_gait import constant_run

    slips = [_stance_slip(J, m.clearance)[0] for m, J in (constant_run(6.0, 150, legs=1.06),
                                                          constant_run(6.0, 150, legs=1.06, gait_knows_legs=False))]
    assert slips[0] < 0.05 < slips[1], slips
