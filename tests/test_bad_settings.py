"""Meaningless settings and unreadable settings files get one clear line naming the file, the setting and
what was expected: never a traceback, a run that silently ignores an option, or garbage data."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import pytest
from click.testing import CliRunner

from fieldsdk import InputError
from fieldsdk.cli import cli
from fieldsdk.io.videojson import write_video_json
from fieldsdk.synth.config import MAX_FRAMES, SynthConfig
from fieldsdk.synth.toy import toy_sequence
from fieldsdk.training.adaptation import AdaptConfig
from fieldsdk.training.simulated_adaptation import SimulateConfig

import cli_errors


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


#: Python reprs an error line must not hold
REPRS = ("np.float", "Decimal(", "ValueError", "UnicodeDecodeError", "\\x")
one_line_error = partial(cli_errors.one_line_error, forbidden=REPRS, stream="output")


@pytest.fixture()
def not_utf8(tmp_path) -> Path:
    p = tmp_path / "b.json"
    p.write_bytes(b"\xff\xfe")
    return p


@pytest.fixture()
def video(tmp_path) -> Path:
    return write_video_json(toy_sequence(frames=6, players=3, seed=0, name="clip"), tmp_path / "clip.video.json")


# -- 1. adapt settings ---------------------------------------------------------------------------------

@pytest.mark.parametrize("setting, needles", [
    ("strengths=[-1]", ("strengths[0]", "greater than 0", "-1")),
    ("strengths=[0]", ("strengths[0]", "greater than 0")),
    ("strengths=[1e308]", ("strengths[0]", "less than or equal to 10")),
    ("minutes=inf", ("'minutes'", "finite")),
    ("strength_spread=inf", ("'strength_spread'", "finite")),
    ("lr=nan", ("'lr'", "finite")),
    ("relative_floor=Infinity", ("'relative_floor'", "finite")),
])
def test_adapt_simulate_refuses_meaningless_settings(runner, tmp_path, video, setting, needles):
    res = runner.invoke(cli, ["adapt", str(video), "--method", "simulate", "--quiet", "--out",
                              str(tmp_path / "s.safetensors"), "--set", "max_steps=2", "--set", setting])
    one_line_error(res, *needles)
    assert not (tmp_path / "s.safetensors").exists()


@pytest.mark.parametrize("setting, needles", [
    ("lr=inf", ("'lr'", "finite")),
    ("grad_clip=nan", ("'grad_clip'", "finite")),
    ("trust=Infinity", ("'trust'", "finite")),
    ('criterion_weights={"reprojection": -1}', ("criterion_weights.reprojection", "greater than or equal to 0")),
    ('criterion_weights={"reprojection": Infinity}', ("criterion_weights.reprojection", "finite")),
    ('criterion_weights={"nosuch": 1}', ("criterion_weights", "nosuch", "reprojection, smoothness")),
    ('criterion_weights={"reprojection": 0}', ("criterion_weights", "at least one weight > 0")),
    ("max_frames=20", ("max_frames 20 is less than one segment (segment_frames 250)",)),
])
def test_adapt_label_free_refuses_meaningless_settings(runner, tmp_path, video, setting, needles):
    res = runner.invoke(cli, ["adapt", str(video), "--quiet", "--out", str(tmp_path / "s.safetensors"),
                              "--set", "guard=none", "--set", setting])
    one_line_error(res, *needles)


def test_every_number_of_the_adapt_configs_is_finite():
    for model in (AdaptConfig, SimulateConfig):
        model()                                           # the defaults stay valid
        for name, info in model.model_fields.items():
            if info.annotation in (float, float | None):
                with pytest.raises(Exception, match="finite"):
                    model(**{name: float("inf")})


# -- 2. settings files that are not UTF-8 ---------------------------------------------------------------

@pytest.fixture(scope="module")
def result_npz(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("result")
    video = write_video_json(toy_sequence(frames=6, players=3, seed=0, name="clip"), d / "clip.video.json")
    res = CliRunner().invoke(cli, ["run", str(video), "--out", str(d / "c.npz"), "--refiner", "none", "-q"])
    assert res.exit_code == 0, res.output
    return d / "c.npz"


def test_plot_and_export_teams_not_utf8(runner, tmp_path, not_utf8, result_npz):
    one_line_error(runner.invoke(cli, ["plot", str(result_npz), "--teams", str(not_utf8), "-o",
                                       str(tmp_path / "x.png")]), str(not_utf8), "not UTF-8 text")
    one_line_error(runner.invoke(cli, ["export", "-f", "kloppy", str(result_npz), "--teams", str(not_utf8), "-o",
                                       str(tmp_path / "k.json")]), str(not_utf8), "not UTF-8 text")


def test_synth_config_not_utf8(runner, tmp_path, not_utf8):
    one_line_error(runner.invoke(cli, ["synth", "--config", str(not_utf8), "--out", str(tmp_path / "s"), "-q"]),
                   str(not_utf8), "not UTF-8 text")


def test_study_protocol_not_utf8(runner, tmp_path):
    p = tmp_path / "b.toml"
    p.write_bytes(b"\xff\xfe")
    res = runner.invoke(cli, ["study", "--cross-family", "--quick", "--protocol", str(p), "-o", str(tmp_path / "st")])
    one_line_error(res, str(p), "not UTF-8 text")


# -- 3. clips too long to simulate ---------------------------------------------------------------------

def test_synth_refuses_more_frames_than_fit_in_memory(runner, tmp_path):
    res = runner.invoke(cli, ["synth", "--sequences", "1", "--frames", "100000000", "-q", "--out",
                              str(tmp_path / "y")])
    one_line_error(res, "--frames", f"{MAX_FRAMES:,}", "GB", code=2)
    assert not (tmp_path / "y").exists()
    from fieldsdk.synth import generate_dataset

    with pytest.raises(InputError, match="expected 2 to"):
        generate_dataset(tmp_path / "y", n_sequences=1, frames=MAX_FRAMES + 1, progress=False)
    with pytest.raises(Exception, match="less than or equal"):
        SynthConfig(frames=MAX_FRAMES + 1)


def test_synth_refuses_a_file_as_output_directory(runner, tmp_path):
    f = tmp_path / "p.npz"
    f.write_bytes(b"x")
    one_line_error(runner.invoke(cli, ["synth", "--sequences", "1", "--frames", "60", "-q", "--out", str(f)]),
                   str(f), "expected an output directory")


# -- 4. meaningless simulator settings -----------------------------------------------------------------

@pytest.mark.parametrize("setting, needles", [
    ("players.height_m=[-1,0]", ("players.height_m[0]", "greater than 0.5", "-1")),
    ("noise.kp_sigma_px=1e308", ("noise.kp_sigma_px", "less than or equal to 100")),
    ("noise.kp_sigma_px=inf", ("noise.kp_sigma_px", "finite")),
    ("players.max_speed=[-5,-1]", ("players.max_speed[0]", "greater than 0")),
    ("noise.strength=[-1,-0.5]", ("noise.strength[0]", "greater than or equal to 0")),
    ("noise.strength=[2,1]", ("noise.strength", "low <= high", "[2, 1]")),
    ("camera.distance_m=[0,0]", ("camera.distance_m[0]", "greater than 0")),
    ("camera.height_m=[-20,-10]", ("camera.height_m[0]", "greater than 0")),
    ("camera.focal_px=[0,0]", ("camera.focal_px[0]", "greater than 0")),
    ("camera.focal_px=[7000,2000]", ("camera.focal_px", "low <= high")),
    ("fps=Infinity", ("'fps'", "finite")),
])
def test_synth_refuses_meaningless_settings(runner, tmp_path, setting, needles):
    res = runner.invoke(cli, ["synth", "--sequences", "1", "--frames", "60", "-q", "--out", str(tmp_path / "s"),
                              "--set", setting])
    line = one_line_error(res, *needles)
    assert "cameras.K" not in line
    assert not (tmp_path / "s").exists()


def test_synth_defaults_and_documented_settings_stay_valid():
    SynthConfig()
    SynthConfig.model_validate({"noise": {"strength": [1.6, 2.4], "strength2d": [0.1, 0.4], "kp_sigma_rel": 0.03,
                                          "calib_rot_sd_deg": 0.05, "bias2d_body_rel": 0.04},
                                "players": {"jump_rate_per_min": 6.0, "players": 6}})


# -- 5. study options ----------------------------------------------------------------------------------

def test_study_refuses_unknown_only_and_ablation_settings(runner, tmp_path):
    data = tmp_path / "sq"
    res = runner.invoke(cli, ["study", str(data), "--quick", "-o", str(tmp_path / "st"), "--only", "nosuch",
                              "--n-boot", "10"])
    one_line_error(res, "--only", "nosuch", "tcn_residual")
    res = runner.invoke(cli, ["study", str(data), "--quick", "-o", str(tmp_path / "st"), "--ablation-set",
                              "nosuch=1", "--n-boot", "10"])
    one_line_error(res, "--ablation-set", "nosuch", "not a training setting")
    res = runner.invoke(cli, ["study", str(data), "--quick", "-o", str(tmp_path / "st"), "--set",
                              "optim.lr=-1", "--n-boot", "10"])
    one_line_error(res, "--set", "optim.lr", "greater than 0")
    assert not data.exists()                               # refused before any data was simulated


def test_study_refuses_a_file_as_data_root(runner, tmp_path):
    f = tmp_path / "p.npz"
    f.write_bytes(b"x")
    for quick in (["--quick"], []):
        res = runner.invoke(cli, ["study", str(f), *quick, "-o", str(tmp_path / "st"), "--n-boot", "10"])
        one_line_error(res, str(f), "expected a data directory")


# -- 6. run options that need another ------------------------------------------------------------------

def test_run_refuses_options_that_need_another(runner, tmp_path, video):
    out = tmp_path / "c.npz"
    one_line_error(runner.invoke(cli, ["run", str(video), "--calibration", "nosuch.json", "--out", str(out), "-q"]),
                   "--calibration needs --calibration-source", code=2)
    one_line_error(runner.invoke(cli, ["run", str(video), "--ray-address", "X", "--out", str(out), "-q"]),
                   "--ray-address needs --executor ray", code=2)
    assert not out.exists()
