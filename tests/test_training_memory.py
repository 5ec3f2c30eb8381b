"""A training split's memory: clips read one at a time, only the rows windows read, statistics in chunks.

The arrays a batch gathers must be what they were when every clip was held and every track slot
kept: these tests rebuild the full ``T*N`` layout of each clip directly and compare window by window.
"""

import numpy as np
import pytest
import torch

from fieldsdk import InputError
from fieldsdk.core.memory import release_freed_memory
from fieldsdk.refiners import features as feature_module
from fieldsdk.refiners.features import FeatureStats
from fieldsdk.refiners.windows import track_windows
from fieldsdk.registry import get_registry
from fieldsdk.training import load_config, prepare_data
from fieldsdk.training import training_data
from fieldsdk.training.dataset import FIELDS, build_split, load_split_sequences, sequence_arrays

from refiner_data import noisy_toy, write_data_root


class TestFeatureStatsInChunks:
    def _rows(self, n=1000, F=7):
        rng = np.random.default_rng(1)
        x = (rng.standard_normal((n, F)) * rng.uniform(0.1, 500, F) + rng.uniform(-50, 50, F)).astype(np.float32)
        x[rng.random((n, F)) < 0.05] = np.nan
        x[3, 2] = np.inf
        return x

    def test_chunks_and_arrays_give_the_same_statistics(self, monkeypatch):
        x = self._rows()
        whole = FeatureStats.fit([x])
        monkeypatch.setattr(feature_module, "STATS_CHUNK_ROWS", 37)
        assert FeatureStats.fit([x]) == whole
        assert FeatureStats.fit(x[i:i + 100] for i in range(0, len(x), 100)) == whole      # a generator too

    def test_statistics_match_numpy_over_finite_entries(self):
        x = self._rows().astype(np.float64)
        s = FeatureStats.fit([x])
        ok = np.isfinite(x)
        mean = np.array([x[ok[:, j], j].mean() for j in range(x.shape[1])])
        std = np.array([x[ok[:, j], j].std() for j in range(x.shape[1])])
        np.testing.assert_allclose(s.mean, mean, rtol=1e-9)
        np.testing.assert_allclose(s.std, std, rtol=1e-6)

    def test_no_rows_is_a_clear_error(self):
        with pytest.raises(ValueError, match="no feature rows"):
            FeatureStats.fit([])

    def test_in_place_equals_a_copy_and_a_copy_leaves_the_input(self, monkeypatch):
        x = self._rows()
        s = FeatureStats.fit([x])
        kept = x.copy()
        copied = s.apply(x)
        np.testing.assert_array_equal(x, kept, strict=True)
        assert copied.dtype == np.float32 and np.isfinite(copied).all() and np.abs(copied).max() <= s.clip
        monkeypatch.setattr(feature_module, "STATS_CHUNK_ROWS", 64)
        y = x.copy()
        out = s.apply(y, inplace=True)
        assert out is y
        np.testing.assert_array_equal(out, copied)
        z = kept.astype(np.float64)                 # not float32: copied, the input untouched
        np.testing.assert_array_equal(s.apply(z, inplace=True), copied)
        np.testing.assert_array_equal(z, kept.astype(np.float64))


def _full_layout(seqs, cfg):
    """Each clip's arrays in the full ``T*N`` layout, its windows' flat indices into it (the layout before)."""
    init = get_registry().create("initializer", cfg.initializer, {})
    out = []
    for s in seqs:
        a = sequence_arrays(s, init, cfg.features)
        valid = a.pop("_valid_tn")
        w = track_windows(valid, cfg.window, cfg.stride)
        out.append((a, w.frames * valid.shape[1] + w.player[:, None]))
    return out


class TestBuildSplitRows:
    def test_windows_read_what_the_full_layout_holds(self, tmp_path):
        root = write_data_root(tmp_path / "d", sizes=(("train", 3), ("val", 1)))
        cfg = load_config("tcn", {"features.pitch": False})
        seqs = load_split_sequences(root, "train")
        data, fs, _ = build_split(seqs, features=cfg.features)
        full = _full_layout(seqs, cfg)
        rows = sum(len(a["x"]) for a, _ in full)
        assert data.arrays["x"].shape[0] < rows        # player 0's absent frames before its track: no rows
        assert data.arrays["in_mask"].sum() == sum(a["in_mask"].sum() for a, _ in full)
        k = 0
        for a, flat in full:
            for f in flat:
                got = data.batch([k])
                for name in FIELDS:
                    want = a[name][f]
                    if name == "x":
                        want = fs.apply(want)
                    np.testing.assert_array_equal(got[name][0].numpy(), want, err_msg=name)
                k += 1
        assert k == len(data)
        read = torch.zeros(len(data.arrays["x"]), dtype=torch.bool)
        read[data.windows.reshape(-1)] = True
        assert bool((read | data.arrays["in_mask"]).all())    # no row that nothing reads

    def test_a_lazy_iterable_builds_the_same_split(self, tmp_path):
        root = write_data_root(tmp_path / "d", sizes=(("train", 3), ("val", 1)))
        seqs = load_split_sequences(root, "train")
        a, fa, ta = build_split(seqs)
        b, fb, tb = build_split((s for s in load_split_sequences(root, "train")), total=3)
        assert (fa, ta) == (fb, tb) and a.description == b.description
        for k in a.arrays:
            torch.testing.assert_close(a.arrays[k], b.arrays[k], rtol=0, atol=0)
        assert torch.equal(a.windows, b.windows) and torch.equal(a.unique, b.unique)


class TestSplitSequences:
    def test_every_root_is_checked_before_a_clip_is_read(self, tmp_path, monkeypatch):
        root = write_data_root(tmp_path / "d", sizes=(("train", 2), ("val", 1)))
        reads = []
        real = training_data.read_training_sequence
        monkeypatch.setattr(training_data, "read_training_sequence", lambda d, n: reads.append(n) or real(d, n))
        cfg = load_config("tcn", {"data.val_roots": [str(tmp_path / "nowhere")]})
        with pytest.raises(InputError, match="missing split directory 'val/'"):
            prepare_data(cfg, root, progress=False)
        assert reads == []

    def test_mirrored_reads_the_originals_then_their_mirrors(self, tmp_path):
        root = write_data_root(tmp_path / "d", sizes=(("train", 2),))
        seqs = training_data.SplitSequences(root, "train", None, mirrored=True)
        assert len(seqs) == 4
        assert [s.name for s in seqs] == ["train0", "train1", "train0-mirror", "train1-mirror"]
        assert len(training_data.SplitSequences([root], "train", 1)) == 1

    def test_a_clip_without_ground_truth_is_refused_before_any_is_read(self, tmp_path, monkeypatch):
        from fieldsdk.io.fifa import write_fifa_dir
        seqs = [noisy_toy(0, name="gt"), noisy_toy(1, name="nogt").model_copy(update={"joints_world_gt": None})]
        write_fifa_dir(tmp_path / "d" / "train", seqs)
        reads = []
        monkeypatch.setattr(training_data, "read_training_sequence", lambda d, n: reads.append(n))
        with pytest.raises(InputError, match="training needs ground truth: joints_3d_gt/ is missing"):
            training_data.SplitSequences(tmp_path / "d", "train", None)
        assert reads == []
        assert len(training_data.SplitSequences(tmp_path / "d", "train", 1)) == 1     # the first alone has it


def test_release_freed_memory_is_safe_to_call():
    assert release_freed_memory() in (True, False)
