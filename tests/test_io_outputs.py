"""Result files (.npz, .json, submission.npz) and atomic writing: no partial file on failure."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from fieldsdk import Pipeline
from fieldsdk.io import atomic, outputs
from fieldsdk.result import read_result
from fieldsdk.core.joints import FIFA15_INDICES
from fieldsdk.synth.toy import toy_sequence


@pytest.fixture(scope="module")
def results():
    pipe = Pipeline(initializer="ray-ground", refiner="none")
    out = []
    for seed, name in ((0, "a"), (1, "b")):
        s = toy_sequence(frames=5, players=3, seed=seed, name=name)
        boxes = s.observations.boxes.copy()
        boxes[2, 1] = np.nan                                   # one absent player-frame
        obs = s.observations.model_copy(update={"boxes": boxes})
        out.append(pipe.process(s.model_copy(update={"observations": obs})))
    return out


def test_npz_arrays_dtypes_and_metadata(tmp_path, results):
    r = results[0]
    path = outputs.write_result(r, tmp_path / "poses.npz")
    z = outputs.read_result_npz(path)
    assert z["joints_world"].shape == (5, 3, 25, 3) and z["joints_world"].dtype == np.float32
    assert z["root_cam"].shape == z["root_init_cam"].shape == (5, 3, 3)
    assert z["valid"].dtype == bool and z["invalid_reason"].dtype == np.uint8
    assert not z["valid"][2, 1] and np.isnan(z["joints_world"][2, 1]).all()
    assert z["invalid_reason"][2, 1] == 1 and z["valid"].sum() == 14
    np.testing.assert_array_equal(z["joints_world"], r.joints_world.astype(np.float32))
    meta = z["metadata"]
    assert meta["format"] == "fieldsdk.result" and meta["sequence"] == "a"
    assert meta["initializer"] == {"name": "ray-ground", "package": "fieldsdk", "version": meta["fieldsdk_version"],
                                   "config": {"foot": "image", "foot_band_m": 0.03}}
    assert meta["refiner"]["name"] == "none" and meta["refiner"]["package"] == "fieldsdk"
    assert meta["summary"]["valid"] == 14 and meta["summary"]["metrics"]["root_error_cm"] < 1e-3
    assert meta["invalid_reason_codes"]["1"] == "ABSENT"
    with np.load(path, allow_pickle=False) as raw:             # no pickles needed to read it
        assert set(raw.files) == {"joints_world", "root_cam", "root_init_cam", "valid", "invalid_reason",
                                  "metadata"}


def test_result_read_back(tmp_path, results):
    r = results[0]
    back = read_result(outputs.write_result(r, tmp_path / "p.npz"))
    np.testing.assert_array_equal(back.joints_world, r.joints_world.astype(np.float32))
    np.testing.assert_array_equal(back.invalid_reason, r.invalid_reason)
    assert back.sequence == "a" and back.metadata["initializer"]["name"] == "ray-ground"
    assert "summary" not in back.metadata and back.summary()["valid"] == r.summary()["valid"]
    again = read_result(outputs.write_result(back, tmp_path / "q.npz"))
    assert again.metadata == back.metadata


def test_damaged_result_file(tmp_path):
    from fieldsdk.core.errors import InputError

    path = tmp_path / "p.npz"
    path.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(InputError, match="not a readable result .npz") as info:
        read_result(path)
    assert info.value.file == str(path)


def test_json_output(tmp_path, results):
    path = outputs.write_result(results[0], tmp_path / "poses.json")
    doc = json.loads(path.read_text())                          # strict JSON: no NaN tokens
    assert doc["joints_world"][2][1][0] == [None, None, None]
    np.testing.assert_allclose(np.array(doc["joints_world"][0], dtype=float),
                               results[0].joints_world[0], atol=1e-5)
    assert doc["valid"][2][1] is False and doc["initializer"]["name"] == "ray-ground"
    # and read back like the .npz: the same arrays to 10 µm, NaN where null, the run's settings
    back, ref = read_result(path), results[0]
    assert outputs.is_result_file(path) and back.sequence == ref.sequence and back.fps == ref.fps
    np.testing.assert_allclose(back.joints_world, ref.joints_world, atol=1e-5)
    np.testing.assert_array_equal(back.valid, ref.valid)
    np.testing.assert_array_equal(back.invalid_reason, ref.invalid_reason)
    assert back.metadata["initializer"] == read_result(ref.save(tmp_path / "same.npz")).metadata["initializer"]


def test_a_video_json_is_not_a_result_file(tmp_path):
    from fieldsdk.io.videojson import write_video_json

    clip = write_video_json(toy_sequence(frames=3, players=2), tmp_path / "clip.video.json")
    assert not outputs.is_result_file(clip)


def test_fifa_submission(tmp_path, results):
    path = outputs.write_fifa_submission(results, tmp_path / "submission.npz")
    sub = outputs.read_submission(path)
    assert sorted(sub) == ["a", "b"]
    for r in results:
        arr = sub[r.sequence]
        assert arr.shape == (3, 5, 15, 3) and arr.dtype == np.float32
        np.testing.assert_array_equal(arr[1, 0], r.joints_world[0, 1][list(FIFA15_INDICES)])
        assert np.isnan(arr[1, 2]).all()


def test_outputs_are_ordinary_files(tmp_path, results):
    path = outputs.write_result(results[0], tmp_path / "p.npz")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask


def test_unknown_format(tmp_path, results):
    from fieldsdk.core.errors import InputError

    with pytest.raises(InputError, match="unknown output format 'csv'"):
        outputs.write_result(results[0], tmp_path / "p.csv", format="csv")


class Boom(RuntimeError):
    pass


def test_a_failure_in_the_middle_leaves_no_file(tmp_path, results, monkeypatch):
    """The writer dies after half the bytes are on disk: neither the target nor a temp remains."""
    real = np.savez_compressed

    def half_then_die(fh, **arrays):
        real(fh, **arrays)
        fh.truncate(fh.tell() // 2)
        raise Boom("disk full")

    monkeypatch.setattr(outputs.np, "savez_compressed", half_then_die)
    for call in (lambda: outputs.write_result(results[0], tmp_path / "p.npz"),
                 lambda: outputs.write_fifa_submission(results, tmp_path / "submission.npz")):
        with pytest.raises(Boom):
            call()
    assert list(tmp_path.iterdir()) == []


def test_existing_file_survives_a_failed_rewrite(tmp_path, results, monkeypatch):
    path = outputs.write_result(results[0], tmp_path / "p.npz")
    before = path.read_bytes()
    monkeypatch.setattr(outputs.np, "savez_compressed", lambda *a, **k: (_ for _ in ()).throw(Boom()))
    with pytest.raises(Boom):
        outputs.write_result(results[1], path)
    assert path.read_bytes() == before and list(tmp_path.iterdir()) == [path]


def test_several_files_all_or_none(tmp_path, results, monkeypatch):
    paths = [tmp_path / "out" / "a.npz", tmp_path / "out" / "b.npz"]
    calls = []
    real = outputs._save_npz

    def second_fails(result, tmp):
        calls.append(result.sequence)
        real(result, tmp)
        if len(calls) == 2:
            raise Boom("second file failed")

    monkeypatch.setattr(outputs, "_save_npz", second_fails)
    monkeypatch.setitem(outputs._SAVERS, "npz", second_fails)
    with pytest.raises(Boom):
        outputs.write_results(results, paths, "npz")
    assert calls == ["a", "b"] and list((tmp_path / "out").iterdir()) == []
    monkeypatch.undo()
    assert [p.name for p in outputs.write_results(results, paths, "npz")] == ["a.npz", "b.npz"]
    assert all(p.is_file() for p in paths)


def test_atomic_paths_refuses_duplicates(tmp_path):
    with pytest.raises(ValueError, match="duplicate"):
        with atomic.atomic_paths([tmp_path / "x", tmp_path / "x"]):
            pass


def test_save_into_a_directory_names_the_file_after_the_sequence(tmp_path, results):
    r = results[0]
    (tmp_path / "out").mkdir()
    assert r.save(tmp_path / "out") == tmp_path / "out" / "a.npz"
    assert r.save(f"{tmp_path}/new/") == tmp_path / "new" / "a.npz"
    assert r.save(tmp_path / "out", format="json") == tmp_path / "out" / "a.json"
    assert r.save(tmp_path / "out", format="fifa-submission") == tmp_path / "out" / "a_submission.npz"
    assert read_result(tmp_path / "out" / "a.npz").sequence == "a"          # not overwritten by it
    assert read_result(tmp_path / "new" / "a.npz").sequence == "a"
    # a bare name gets the format's suffix, so that plot, export and evaluate recognise the file
    assert r.save(tmp_path / "poses") == tmp_path / "poses.npz" and outputs.is_result_file(tmp_path / "poses.npz")
    assert r.save(tmp_path / "poses", format="json") == tmp_path / "poses.json"


@pytest.mark.parametrize("name,fmt", [("b.npz", "json"), ("b.json", "npz")])
def test_save_refuses_a_suffix_of_the_other_format(tmp_path, results, name, fmt):
    with pytest.raises(outputs.InputError, match=f"a {fmt} result is not written to a .{name.split('.')[1]} file"):
        results[0].save(tmp_path / name, format=fmt)
    assert not (tmp_path / name).exists()


def test_save_refuses_what_the_reader_would_refuse(tmp_path, results):
    r = results[0]
    bad = r.model_copy(update={"valid": np.ones_like(r.valid)})          # valid where ABSENT
    with pytest.raises(outputs.InputError, match=r"bad\.npz.*not written.*valid but its reason code is 1") as e:
        bad.save(tmp_path / "bad.npz")
    assert "frame 2, player 1" in str(e.value)
    short = r.model_copy(update={"root_cam": r.root_cam[:-1]})
    with pytest.raises(outputs.InputError, match="field 'root_cam': not written.*expected shape"):
        short.save(tmp_path / "short.npz")
    assert not (tmp_path / "bad.npz").exists() and not (tmp_path / "short.npz").exists()


def test_metadata_a_stage_describes_with_paths_sets_and_arrays_is_written(tmp_path, results):
    from pathlib import Path

    r = results[0]
    odd = r.model_copy(update={"metadata": {**r.metadata, "extra": {"path": Path("/x/w.safetensors"),
                                                                    "tags": {"b", "a"}, "arr": np.arange(3)}}})
    meta = outputs.read_result_npz(odd.save(tmp_path / "odd.npz"))["metadata"]
    assert meta["extra"] == {"path": "/x/w.safetensors", "tags": ["a", "b"], "arr": [0, 1, 2]}
