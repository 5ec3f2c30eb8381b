"""Training inputs: several data roots pooled, and fine-tuning with fewer feature groups."""

import re

import numpy as np
import pytest
import torch

from fieldsdk import WeightsError
from fieldsdk.refiners.features import FeatureConfig, FeatureStats
from fieldsdk.refiners.model import ModelSpec, RefinerModel, TargetStats
from fieldsdk.training import load_config, prepare_data, train
from fieldsdk.training.init_weights import feature_columns, narrow_features
from fieldsdk.refiners.weights import load_model

from refiner_data import write_data_root

TINY = {"net": {"channels": 16, "blocks": 1, "head_hidden": 8}, "optim.batch_size": 8, "optim.lr": 3e-3}


def _model(arch: str, features: FeatureConfig) -> RefinerModel:
    F = features.size
    spec = ModelSpec(arch=arch, features=features,
                     feature_stats=FeatureStats(mean=list(np.linspace(-1, 1, F)), std=list(np.linspace(1, 2, F))),
                     target_stats=TargetStats(mean=[0.0] * 3, std=[1.0] * 3))
    torch.manual_seed(0)
    return RefinerModel.create(spec)


class TestNarrowFeatures:
    def test_columns_follow_the_groups(self):
        full, no_pitch = FeatureConfig(), FeatureConfig(pitch=False, box=False)
        cols = feature_columns(full, no_pitch)
        assert len(cols) == no_pitch.size == 370 - 150 - 5
        s = full.slices()
        assert not set(cols) & set(range(s["pitch"].start, s["pitch"].stop))
        assert not set(cols) & set(range(s["box"].start, s["box"].stop))
        assert list(cols) == sorted(cols)

    @pytest.mark.parametrize("arch", ["mlp", "tcn", "transformer"])
    def test_equals_the_full_model_with_dropped_groups_at_their_mean(self, arch):
        full_cfg = FeatureConfig(joint_mask=arch != "transformer")
        m = _model(arch, full_cfg)
        x = torch.randn(2, 41, full_cfg.size)
        mask = torch.ones(2, 41, dtype=torch.bool)
        target = FeatureConfig(joint_mask=full_cfg.joint_mask, pitch=False)
        x0 = x.clone()
        s = full_cfg.slices()["pitch"]
        x0[..., s] = 0.0                 # standardised features at the training mean
        ref = m.predict_windows(x0, mask)
        n = narrow_features(m, target)
        cols = torch.from_numpy(feature_columns(full_cfg, target))
        got = n.predict_windows(x[..., cols], mask)
        torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-5)
        assert n.spec.features == target and len(n.spec.feature_stats.mean) == target.size
        assert n.spec.feature_stats.mean == [m.spec.feature_stats.mean[i] for i in cols.tolist()]

    def test_a_group_the_weights_lack_is_refused(self):
        m = _model("mlp", FeatureConfig(pitch=False))
        with pytest.raises(WeightsError, match="without the feature group.*pitch"):
            narrow_features(m, FeatureConfig())


def test_fine_tuning_without_a_group_and_on_pooled_roots(tmp_path):
    a = write_data_root(tmp_path / "a")
    b = write_data_root(tmp_path / "b", sizes=(("train", 2), ("val", 1), ("test", 1)))
    cfg = load_config("tcn", {**TINY, "optim.epochs": 1, "optim.steps_per_epoch": 2})
    tr_a, _, _, _ = prepare_data(cfg, a, progress=False)
    tr_ab, va_ab, _, _ = prepare_data(cfg, [a, b], progress=False)
    assert tr_ab.description["player_frames"] > tr_a.description["player_frames"]
    assert tr_ab.description["root"] == [str(a), str(b)]
    first = train(cfg, [a, b], tmp_path / "full", progress=False, log=lambda m: None)
    msgs = []
    cfg2 = load_config("tcn", {**TINY, "optim.epochs": 1, "optim.steps_per_epoch": 2,
                               "features.pitch": False, "init_weights": first["model"]})
    s = train(cfg2, [a, b], tmp_path / "narrow", progress=False, log=msgs.append)
    m = load_model(s["model"])
    assert m.spec.features.size == 220 and any("fine-tuning from" in x for x in msgs)
    cfg3 = load_config("tcn", {**TINY, "optim.epochs": 1, "init_weights": s["model"]})
    with pytest.raises(WeightsError, match="without the feature group"):
        train(cfg3, a, tmp_path / "wider", progress=False, log=lambda m: None)


def test_airborne_windows_are_oversampled(tmp_path):
    from fieldsdk.training.dataset import SplitData
    air = torch.zeros(100, dtype=torch.bool)
    air[40:45] = True
    windows = torch.arange(100).unfold(0, 10, 10)          # 10 windows of 10 frames; window 4 is airborne
    d = SplitData({"airborne": air}, windows, torch.ones_like(windows, dtype=torch.bool))
    assert d.window_weights(1.0) is None
    w = d.window_weights(5.0)
    assert w[4] == 5.0 and (np.delete(w, 4) == 1.0).all()
    none_air = SplitData({"airborne": torch.zeros(100, dtype=torch.bool)}, windows, d.unique)
    assert none_air.window_weights(5.0) is None
    # and the trainer logs and uses it on real split data (the toy clips jump now and then or not at all)
    root = write_data_root(tmp_path / "a")
    cfg = load_config("tcn", {**TINY, "optim.epochs": 1, "optim.steps_per_epoch": 2, "data.airborne_weight": 4.0})
    tr, _, _, _ = prepare_data(cfg, root, progress=False)
    assert tr.arrays["airborne"].dtype == torch.bool and len(tr.arrays["airborne"]) == len(tr.arrays["x"])
    msgs = []
    train(cfg, root, tmp_path / "run", progress=False, log=msgs.append)
    assert any("airborne windows sampled 4x" in m for m in msgs) == bool(tr.window_weights(4.0) is not None)


def test_validation_on_other_roots_than_training(tmp_path):
    """data.val_roots: the model is selected on those roots' val split; the training roots need none."""
    import shutil
    a = write_data_root(tmp_path / "a")
    v = write_data_root(tmp_path / "v", sizes=(("train", 1), ("val", 2), ("test", 1)))
    shutil.rmtree(tmp_path / "a" / "val")
    plain = load_config("tcn", {**TINY, "optim.epochs": 1, "optim.steps_per_epoch": 2})
    with pytest.raises(Exception, match="val"):
        prepare_data(plain, a, progress=False)
    cfg = load_config("tcn", {**TINY, "optim.epochs": 1, "optim.steps_per_epoch": 2, "data.val_roots": [str(v)]})
    tr, va, _, _ = prepare_data(cfg, a, progress=False)
    _, va_v, _, _ = prepare_data(plain, v, progress=False)
    assert tr.description["root"] == str(a) and va.description["root"] == str(v)
    assert va.description["player_frames"] == va_v.description["player_frames"]
    s = train(cfg, a, tmp_path / "run", progress=False, log=lambda m: None)
    assert np.isfinite(s["best_val_root_error_cm"])
    assert s["metrics"]["val_player_frames"] == va_v.description["player_frames"]


def test_mirror_augmentation_adds_each_training_clip_mirrored(tmp_path):
    """data.mirror: the train split holds every clip and its mirror image (same player-frames, the
    residual targets' x mirrored), the val split is left as it is."""
    root = write_data_root(tmp_path / "a")
    plain = load_config("tcn", {**TINY, "optim.epochs": 1})
    both = load_config("tcn", {**TINY, "optim.epochs": 1, "data.mirror": True})
    tr, va, _, _ = prepare_data(plain, root, progress=False)
    trm, vam, _, _ = prepare_data(both, root, progress=False)
    names = tr.description["sequences"]
    assert trm.description["sequences"] == names + [f"{n}-mirror" for n in names]
    assert trm.description["player_frames"] == 2 * tr.description["player_frames"]
    assert vam.description["sequences"] == va.description["sequences"]
    n = len(tr.arrays["x"])
    m = tr.arrays["tgt_mask"]
    flip = torch.tensor([-1.0, 1.0, 1.0])
    for key in ("init", "gt_root"):                   # camera-axes roots: x mirrored, y and z the same
        torch.testing.assert_close(trm.arrays[key][n:][m], tr.arrays[key][m] * flip, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("overrides, needle", [
    ({"mode.x": 1}, "'mode' is a setting of its own ('residual'), not a group of settings"),
    ({"net.foo": 1}, "net.foo: not a setting of the tcn network; its settings: channels"),
    ({"net.in_features": 5}, "net.in_features: set by fieldsdk"),
    ({"net.dropout": 2}, "net: the tcn network cannot be built with {'dropout': 2} (dropout probability"),
    ({"arch": "mlp", "net": {"hidden": 7}}, "the mlp network cannot be built"),
    ({"device": "banana"}, "not a torch device: 'banana'"),
])
def test_settings_that_cannot_train_are_one_line_errors_before_any_data_are_read(overrides, needle):
    from fieldsdk import InputError

    with pytest.raises(InputError, match=re.escape(needle)):
        load_config("tcn", overrides)


@pytest.mark.skipif(torch.cuda.is_available(), reason="a machine with a GPU runs device=cuda")
def test_cuda_without_a_gpu_is_refused():
    from fieldsdk import InputError

    with pytest.raises(InputError, match="no CUDA GPU is available"):
        load_config("tcn", {"device": "cuda"})


def test_resume_refuses_other_data_and_a_fresh_run_refuses_an_old_runs_directory(tmp_path):
    from fieldsdk import InputError

    a, b = write_data_root(tmp_path / "a"), write_data_root(tmp_path / "b", sizes=(("train", 2), ("val", 1)))
    cfg = load_config("tcn", {**TINY, "optim.epochs": 1, "optim.steps_per_epoch": 2})
    train(cfg, a, tmp_path / "run", progress=False, log=lambda m: None)
    with pytest.raises(InputError, match="holds a training run \\(model.safetensors, last.safetensors"):
        train(cfg, a, tmp_path / "run", progress=False, log=lambda m: None)
    more = load_config("tcn", {**TINY, "optim.epochs": 2, "optim.steps_per_epoch": 2, "threads": 2})
    with pytest.raises(WeightsError, match="checkpoint was trained on other data \\(train: 3 sequences there, 2 now"):
        train(more, b, tmp_path / "run", resume=True, progress=False, log=lambda m: None)
    other = load_config("tcn", {**TINY, "optim.epochs": 2, "optim.steps_per_epoch": 2, "optim.lr": 1e-4})
    with pytest.raises(WeightsError, match="different config \\(optim.lr 0.003 there, 0.0001 now\\)"):
        train(other, a, tmp_path / "run", resume=True, progress=False, log=lambda m: None)
    # more epochs and another thread count: the same run, resumed
    train(more, a, tmp_path / "run", resume=True, progress=False, log=lambda m: None)


def test_a_checkpoint_written_on_a_gpu_resumes_on_a_cpu():
    """The device is where a run goes on, not part of it: a stored ``device=cuda`` is not validated here."""
    from fieldsdk.training.resume import config_difference, resumable_config

    here = load_config("tcn", {**TINY, "threads": 2}).model_dump(mode="json")
    there = {**here, "device": "cuda", "threads": 1}
    assert config_difference(resumable_config(there), resumable_config(here)) == ""
