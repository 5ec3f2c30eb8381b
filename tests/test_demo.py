"""`fieldsdk demo`: the README's first command runs end to end on the built-in clip."""

from click.testing import CliRunner

from fieldsdk.cli import cli


def test_demo_writes_results_and_the_learned_refiner_beats_geometry(tmp_path):
    from fieldsdk.demo import run_demo

    lines = []
    summaries = run_demo(tmp_path, echo=lines.append)
    assert (tmp_path / "demo.video.json").is_file()
    assert set(summaries) == {"ray-ground+none", "contact-aware+none", "ray-ground+tcn"}
    for key in summaries:
        init, ref = key.split("+")
        assert (tmp_path / f"poses_{init}_{ref}.npz").is_file()
    geo = summaries["ray-ground+none"]["metrics"]["root_error_cm"]
    tcn = summaries["ray-ground+tcn"]["metrics"]["root_error_cm"]
    assert tcn < 0.75 * geo
    assert "generated, not real data" in lines[0]


def test_demo_command(tmp_path):
    res = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    assert "root error" in res.output and "World MPJPE" in res.output
