"""Exports: tidy table (pandas, Parquet, CSV), kloppy TrackingDataset (exact positions),
FIFA submission, rerun recording, `fieldsdk export`, and the missing-extra messages."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from fieldsdk import InputError, Pipeline
from fieldsdk.cli import cli
from fieldsdk.export import (
    COLUMNS, MissingDependencyError, export, fieldsdk_coordinate_system, kloppy_positions, to_columns, to_kloppy,
)
from fieldsdk.export.table import player_names
from fieldsdk.io.outputs import read_submission
from fieldsdk.evaluation.metrics import root_errors
from fieldsdk.synth.toy import toy_sequence
from fieldsdk.core.data import Observations
from fieldsdk.core.validity import Invalid

pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def seq():
    return toy_sequence(frames=8, players=4, seed=2)


@pytest.fixture(scope="module")
def result(seq):
    """A toy result with one absent and one invalid player-frame, and a small error vs ground truth."""
    r = Pipeline().run(seq)
    jw = r.joints_world.copy()
    jw += np.float32(0.01)                                   # 1 cm off in every axis
    valid, code = r.valid.copy(), r.invalid_reason.copy()
    jw[2, 1] = np.nan
    valid[2, 1], code[2, 1] = False, int(Invalid.ABSENT)
    jw[5, 3] = np.nan
    valid[5, 3], code[5, 3] = False, int(Invalid.NO_FOOT)
    return r.model_copy(update={"joints_world": jw, "valid": valid, "invalid_reason": code})


def test_tidy_table_columns_and_values(result):
    df = result.to_dataframe()
    assert tuple(df.columns) == COLUMNS
    T, N = result.valid.shape
    assert len(df) == (T * N - 1) * 25                        # the absent player-frame is left out
    assert len(result.to_dataframe(include_absent=True)) == T * N * 25
    row = df[(df.frame == 4) & (df.track == 2) & (df.joint == "LAnkle")].iloc[0]
    np.testing.assert_array_equal([row.x, row.y, row.z], result.joints_world[4, 2, 14])
    assert row.player == player_names(result)[2] and row.joint_index == 14 and row.valid
    assert row.time == pytest.approx(4 / result.fps) and row.sequence == result.sequence
    np.testing.assert_allclose(row.root_error, root_errors(result.joints_world.astype(float),
                                                           result.joints_world_gt)[4, 2], rtol=1e-6)
    assert row.root_error == pytest.approx(np.sqrt(3) * 0.01, rel=1e-3)
    bad = df[(df.frame == 5) & (df.track == 3)]
    assert len(bad) == 25 and not bad.valid.any() and bad.x.isna().all() and set(bad.invalid_reason) == {"NO_FOOT"}
    assert bad.root_error.isna().all()
    no_gt = to_columns(result.model_copy(update={"joints_world_gt": None}))
    assert np.isnan(no_gt["root_error"]).all()


def test_parquet_and_csv_round_trip(result, tmp_path):
    pytest.importorskip("pyarrow")
    df = result.to_dataframe()
    pq = pd.read_parquet(result.export(tmp_path / "t.parquet", "parquet")[0])
    pd.testing.assert_frame_equal(pq, df)
    csv = pd.read_csv(result.export(tmp_path / "t.csv", "csv")[0])
    assert list(csv.columns) == list(COLUMNS) and len(csv) == len(df)
    np.testing.assert_array_equal(csv[["x", "y", "z"]].to_numpy(np.float32), df[["x", "y", "z"]].to_numpy())
    assert not list(tmp_path.glob(".*part"))


def test_kloppy_positions_round_trip_exactly(result):
    pytest.importorskip("kloppy")
    ds = result.to_kloppy()
    ids = player_names(result)
    assert len(ds.frames) == result.valid.shape[0] and ds.metadata.frame_rate == result.fps
    got = kloppy_positions(ds, ids)
    want = np.where(result.valid[..., None], result.root_world[..., :2].astype(np.float64), np.nan)
    np.testing.assert_array_equal(got, want)                 # bit-exact, NaN where invalid
    df = ds.to_df(engine="pandas")                           # kloppy's own tools work on it
    np.testing.assert_array_equal(df[f"{ids[1]}_x"].to_numpy(float), want[:, 1, 0])
    assert ds.frames[3].players_data[ds.metadata.teams[0].players[0]].other_data["z"] == \
        pytest.approx(float(result.root_world[3, 0, 2]))


def test_kloppy_coordinate_systems(result):
    pytest.importorskip("kloppy")
    from kloppy.domain import Orientation

    ds = result.to_kloppy()
    ids = player_names(result)
    xy = result.root_world[..., :2].astype(np.float64)
    norm = kloppy_positions(ds.transform(to_coordinate_system="kloppy"), ids)
    # kloppy's own system: origin top left, y top to bottom, normalised; fieldsdk's y points away
    # from the main camera, i.e. to the top of the usual pitch view
    np.testing.assert_allclose(norm[..., 0], (xy[..., 0] + 52.5) / 105, atol=1e-12)
    np.testing.assert_allclose(norm[..., 1], (34 - xy[..., 1]) / 68, atol=1e-12)
    tracab = kloppy_positions(ds.transform(to_coordinate_system="tracab"), ids)
    np.testing.assert_allclose(tracab, xy * 100, atol=1e-9)    # centre, cm, y up
    back = ds.transform(to_coordinate_system="kloppy").transform(to_coordinate_system=fieldsdk_coordinate_system())
    np.testing.assert_allclose(kloppy_positions(back, ids), np.where(result.valid[..., None], xy, np.nan), atol=1e-12)
    teamed = to_kloppy(result, teams={ids[0]: "away"}, orientation="fixed-home-away")
    assert [len(t.players) for t in teamed.metadata.teams] == [3, 1]
    flipped = teamed.transform(to_orientation=Orientation.STATIC_AWAY_HOME)   # kloppy's tools: a half-turn
    np.testing.assert_allclose(kloppy_positions(flipped, ids), -np.where(result.valid[..., None], xy, np.nan),
                               atol=1e-12)
    from fieldsdk import InputError
    with pytest.raises(InputError, match="teams.*nobody"):
        to_kloppy(result, teams={"nobody": "home"})
    with pytest.raises(InputError, match="unknown orientation 'sideways'.*fixed-home-away"):
        to_kloppy(result, orientation="sideways")
    with pytest.raises(InputError, match="'home' or 'away'"):
        to_kloppy(result, teams={ids[0]: "left"})


def test_fifa_submission_reuses_the_writer(result, tmp_path):
    path = export([result], tmp_path / "submission.npz", "fifa-submission")[0]
    sub = read_submission(path)
    assert list(sub) == [result.sequence]
    np.testing.assert_array_equal(sub[result.sequence], result.fifa_submission())


def test_rerun_recording(result, tmp_path):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    path = result.export(tmp_path / "clip.rrd", "rerun")[0]
    entities = {str(c.entity_path) for c in RrdReader(path).stream()}
    assert {"/world/pitch", "/world/players/joints", "/world/players/bones", "/world/players/roots",
            "/world/ground_truth/joints"} <= entities
    assert not list(tmp_path.glob(".*part"))


@pytest.mark.parametrize("module, fmt, suffix, extra", [
    ("pandas", "csv", ".csv", "export"), ("pyarrow", "parquet", ".parquet", "export"),
    ("kloppy", "kloppy", ".parquet", "export"), ("rerun", "rerun", ".rrd", "rerun")])
def test_missing_optional_dependency_message(result, tmp_path, monkeypatch, module, fmt, suffix, extra):
    monkeypatch.setitem(sys.modules, module, None)          # import now raises ImportError
    with pytest.raises(MissingDependencyError, match=rf"needs the optional package .*pip install 'fieldsdk\[{extra}\]'"):
        export(result, tmp_path / f"out{suffix}", fmt)
    assert not list(tmp_path.iterdir())
    res = CliRunner().invoke(cli, ["export", str(_saved(result, tmp_path)), "-f", fmt, "-o", str(tmp_path / f"o{suffix}")])
    assert res.exit_code == 1 and f"pip install 'fieldsdk[{extra}]'" in res.output and "Traceback" not in res.output


def test_an_installed_package_that_fails_to_import_is_not_called_missing(tmp_path, monkeypatch):
    from fieldsdk.export._optional import require

    pkg = tmp_path / "fakepkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("import psutil_not_here_either\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(MissingDependencyError, match=r"'fakepkg', which is installed but cannot be imported: "
                                                     r"ModuleNotFoundError: No module named 'psutil_not_here_either'"):
        require("fakepkg", "the test export")
    with pytest.raises(MissingDependencyError, match="'nosuchpkg', which is not installed"):
        require("nosuchpkg", "the test export")


def test_a_name_ending_in_a_slash_is_a_directory(result, tmp_path):
    """As fieldsdk run reads --out: 'sub/' is a directory to create, not a file 'sub.npz'."""
    npz = _saved(result, tmp_path)
    run = CliRunner().invoke
    out = run(cli, ["export", str(npz), "-f", "fifa-submission", "-o", str(tmp_path / "sub") + "/"])
    assert out.exit_code == 0, out.output
    assert (tmp_path / "sub" / "submission.npz").is_file() and not (tmp_path / "sub.npz").exists()
    assert export(result, str(tmp_path / "new" / "deeper") + "/", "csv") == \
        [tmp_path / "new" / "deeper" / f"{result.sequence}.csv"]
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="exists and is not a directory"):
        export(result, str(tmp_path / "afile") + "/", "csv")


def _saved(result, tmp_path):
    return result.save(tmp_path / "result.npz")


def test_cli_export(seq, tmp_path):
    from fieldsdk.io.videojson import write_video_json

    clip = write_video_json(seq, tmp_path / "clip.video.json")
    r = Pipeline().run(clip)
    npz = r.save(tmp_path / "r.npz")
    run = CliRunner().invoke
    out = run(cli, ["export", str(npz), "-f", "csv", "-o", str(tmp_path / "t.csv"), "--video", str(clip)])
    assert out.exit_code == 0, out.output
    df = pd.read_csv(tmp_path / "t.csv")
    assert df.root_error.max() < 1e-5                       # noise-free toy: exact up to float32
    out = run(cli, ["export", str(npz), "-f", "csv", "-o", str(tmp_path / "u.csv")])
    assert out.exit_code == 0 and pd.read_csv(tmp_path / "u.csv").root_error.isna().all()
    teams = tmp_path / "teams.json"
    teams.write_text(json.dumps({player_names(r)[0]: "away"}))
    out = run(cli, ["export", str(npz), "-f", "kloppy", "-o", str(tmp_path / "k.csv"), "--coordinates", "kloppy",
                    "--teams", str(teams)])
    assert out.exit_code == 0, out.output
    k = pd.read_csv(tmp_path / "k.csv")
    pid = player_names(r)[2]
    np.testing.assert_allclose(k[f"{pid}_x"], (r.root_world[:, 2, 0] + 52.5) / 105, atol=1e-6)
    out = run(cli, ["export", str(npz), "-f", "csv", "-o", str(tmp_path / "v.csv"), "--coordinates", "kloppy"])
    assert out.exit_code != 0 and "--coordinates does not apply to --format csv" in out.output
    out = run(cli, ["export", str(tmp_path / "missing.npz"), "-f", "csv", "-o", str(tmp_path / "w.csv")])
    assert out.exit_code == 1 and "missing.npz" in out.output and "Traceback" not in out.output
    out = run(cli, ["export", str(npz), "-f", "fifa-submission", "-o", str(tmp_path / "s.npz")])
    assert out.exit_code == 0 and read_submission(tmp_path / "s.npz")[r.sequence].shape == r.fifa_submission().shape
    # a bare name gets the format's suffix, a directory a file named after the sequence
    assert run(cli, ["export", str(npz), "-f", "parquet", "-o", str(tmp_path / "bare")]).exit_code == 0
    assert (tmp_path / "bare.parquet").is_file()
    (tmp_path / "dir").mkdir()
    assert run(cli, ["export", str(npz), "-f", "csv", "-o", str(tmp_path / "dir")]).exit_code == 0
    assert (tmp_path / "dir" / f"{r.sequence}.csv").is_file()
    out = run(cli, ["export", str(npz), str(npz), "-f", "rerun", "-o", str(tmp_path / "rrd")])
    assert out.exit_code == 1 and "share a sequence name" in out.output


def test_kloppy_csv_has_seconds_and_one_dtype_per_column(tmp_path):
    pytest.importorskip("kloppy")
    seq = toy_sequence(frames=6, players=3, seed=0)
    o = seq.observations
    boxes = o.boxes.copy()
    boxes[:2, 1] = np.nan                                   # player 1 absent in frames 0-1
    seq = seq.model_copy(update={"observations": Observations(boxes=boxes, keypoints_2d=o.keypoints_2d,
                                                              pose_3d=o.pose_3d)})
    r = Pipeline().run(seq)
    path = export(r, tmp_path / "k.csv", "kloppy")[0]
    text = path.read_text()
    assert "days" not in text
    k = pd.read_csv(path)
    np.testing.assert_allclose(k["timestamp"], np.arange(6) / r.fps)
    ids = player_names(r)
    assert [c for c in k.columns if c.endswith("_x") and not c.startswith("ball")] == [f"{i}_x" for i in ids]
    for i in ids:
        assert k[f"{i}_x"].dtype == np.float64
        assert (k[f"{i}_track"].dropna() == ids.index(i)).all()
    # written as integers, empty where absent: never "1.0" beside "1"
    body = [ln.split(",") for ln in text.splitlines()]
    col = body[0].index(f"{ids[1]}_track")
    assert [row[col] for row in body[1:]] == ["", "", "1", "1", "1", "1"]


def test_kloppy_parquet_has_the_columns_of_its_csv(result, tmp_path):
    pytest.importorskip("kloppy")
    pytest.importorskip("pyarrow")
    a = pd.read_csv(export(result, tmp_path / "k.csv", "kloppy")[0])
    b = pd.read_parquet(export(result, tmp_path / "k.parquet", "kloppy")[0])
    assert list(b.columns) == list(a.columns)                  # the empty speeds and ball columns too
    ids = player_names(result)
    assert b[f"{ids[0]}_s"].dtype == np.float64 and b[f"{ids[0]}_s"].isna().all()
    np.testing.assert_array_equal(b[f"{ids[0]}_x"].to_numpy(), a[f"{ids[0]}_x"].to_numpy())
