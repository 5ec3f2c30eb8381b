import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from fieldsdk import Pipeline, PluginError, WeightsError
from fieldsdk.cli import cli
from fieldsdk.core.validity import Invalid
from fieldsdk.refiners.features import FeatureConfig, FeatureStats
from fieldsdk.refiners.model import ModelSpec, RefinerModel, TargetStats
from fieldsdk.registry import get_registry
from fieldsdk.refiners.weights import default_weights_path, load_model, save_model

from refiner_data import noisy_toy, write_data_root


def _weights(tmp_path, arch="tcn", mode="residual"):
    feats = FeatureConfig(joint_mask=arch != "transformer")
    spec = ModelSpec(arch=arch, mode=mode, features=feats,
                     feature_stats=FeatureStats(mean=[0.0] * feats.size, std=[1.0] * feats.size),
                     target_stats=TargetStats(mean=[0.0, 0.0, 0.0], std=[0.05, 0.05, 0.2]))
    torch.manual_seed(0)
    return save_model(tmp_path / f"{arch}_{mode}.safetensors", RefinerModel.create(spec))


@pytest.mark.parametrize("arch", ["mlp", "tcn", "transformer"])
def test_learned_refiners_run_in_the_pipeline_deterministically(tmp_path, arch):
    seq = noisy_toy(3, frames=50, players=3)
    pipe = Pipeline(refiner=arch, refiner_config={"weights": str(_weights(tmp_path, arch))})
    a, b = pipe.process(seq), pipe.process(seq)
    np.testing.assert_array_equal(a.joints_world, b.joints_world)
    init = Pipeline(refiner="none").process(seq)
    np.testing.assert_array_equal(a.valid, init.valid)            # invalid frames stay invalid (absent player)
    assert not a.valid[0, 0] and np.isnan(a.root_cam[0, 0]).all()
    d = np.linalg.norm(a.root_cam - init.root_cam, axis=-1)[a.valid]
    assert (d > 0).all() and d.max() < 5.0                         # a residual was added
    assert a.metadata["refiner"]["parameters"] > 1e5


def test_direct_mode_ignores_the_initial_root(tmp_path):
    seq = noisy_toy(3, frames=50, players=2)
    pipe = Pipeline(refiner="tcn", refiner_config={"weights": str(_weights(tmp_path, "tcn", "direct"))})
    init = pipe.initializer_stage.initialize(seq)
    out = pipe.refiner_stage.refine(seq, init)
    ok = init.valid & np.isfinite(out.root_cam).all(-1)
    assert ok.any() and np.linalg.norm(out.root_cam[ok], axis=-1).max() < 2.0   # an absolute root near 0 (untrained)
    # ... at the camera, not where a player stands: the pipeline gives those player-frames no answer
    res = pipe.process(seq)
    assert not res.valid.any() and (res.invalid_reason[ok] == Invalid.REFINER).all()


def test_wrong_weights_are_clear_errors(tmp_path):
    with pytest.raises(WeightsError, match="holds a 'tcn' refiner, expected 'mlp'"):
        Pipeline(refiner="mlp", refiner_config={"weights": str(_weights(tmp_path, "tcn"))}).process(noisy_toy(0))
    with pytest.raises(PluginError, match="batch_size"):
        Pipeline(refiner="tcn", refiner_config={"batch_size": 0})


def test_registered_with_parameter_counts():
    reg = get_registry()
    assert {"none", "mlp", "tcn", "transformer"} <= set(reg.names("refiner"))
    out = CliRunner().invoke(cli, ["refiners"])
    assert out.exit_code == 0
    for arch in ("mlp", "tcn", "transformer"):
        m = load_model(default_weights_path(arch), arch)
        n = m.num_parameters()
        assert reg.get("refiner", arch).cls.summary_fields()["params"] == f"{n / 1e6:.3f}M"
        assert f"{n:,}" in out.output and f"{m.spec.features.size:>6}" in out.output
        metrics = m.metadata.get("metrics", {})
        if "val_init_root_error_cm" in metrics:       # the val error comes with geometry's on the same clips
            assert f"geometry {metrics['val_init_root_error_cm']:.2f} cm on the same clips" in out.output


@pytest.mark.parametrize("arch", ["mlp", "tcn", "transformer"])
def test_shipped_weights_load_and_run(arch):
    path = default_weights_path(arch)
    assert path.is_file(), f"shipped weights missing: {path}"
    res = Pipeline(refiner=arch).process(noisy_toy(5, frames=45, players=2))
    assert res.valid.any() and np.isfinite(res.joints_world[res.valid]).all()
    assert res.metadata["refiner"]["mode"] == "residual"


def test_train_and_bench_commands(tmp_path):
    root = write_data_root(tmp_path / "data", sizes=(("train", 2), ("val", 1), ("test", 1)))
    run = CliRunner().invoke(cli, ["train", str(root), "--config", "mlp", "--out", str(tmp_path / "run"), "--quiet",
                                   "--set", "optim.epochs=1", "--set", "optim.steps_per_epoch=2",
                                   "--install", str(tmp_path / "mlp.safetensors")])
    assert run.exit_code == 0, run.output
    assert (tmp_path / "mlp.safetensors").is_file()
    half = CliRunner().invoke(cli, ["install-weights", str(tmp_path / "mlp.safetensors"), str(tmp_path / "h.safetensors")])
    assert half.exit_code == 0 and "float16" in half.output, half.output
    js = tmp_path / "bench.json"
    out = CliRunner().invoke(cli, ["bench-refiners", str(root), "--model", f"mine=mlp:{tmp_path / 'mlp.safetensors'}",
                                   "--json", str(js)])
    assert out.exit_code == 0, out.output
    rows = json.loads(js.read_text())
    assert [r["model"] for r in rows] == ["geometry only", "mine"]
    assert rows[0]["reduction_pct"] == 0 and np.isfinite(rows[1]["reprojection_px"])
    bad = CliRunner().invoke(cli, ["train", str(tmp_path), "--out", str(tmp_path / "r2"), "--quiet"])
    assert bad.exit_code == 1 and "missing split directory 'train/'" in bad.output


def test_a_refiner_after_another_initializer_than_it_was_trained_on_warns(tmp_path):
    import warnings

    from fieldsdk import InitializerMismatchWarning, Pipeline
    from fieldsdk.synth.toy import toy_sequence

    seq = toy_sequence(frames=12, players=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", InitializerMismatchWarning)
        Pipeline(initializer="ray-ground", refiner="tcn").process(seq)          # what it was trained on
    with pytest.warns(InitializerMismatchWarning, match="trained on 'ray-ground'.*after 'box-height'"):
        Pipeline(initializer="box-height", refiner="tcn").process(seq)


def test_the_paper_recipe_tcn_ships_as_a_named_variant():
    """The default tcn is the generalised one (issue 11); the paper-recipe weights stay by name."""
    from fieldsdk.refiners.weights import shipped_variants

    assert "paper" in shipped_variants("tcn")
    default, paper = load_model(default_weights_path("tcn"), "tcn"), load_model(default_weights_path("tcn", "paper"), "tcn")
    assert paper.spec.features.pitch and not default.spec.features.pitch      # the feature-group study
    w = next(iter(default.net.state_dict()))
    assert not np.array_equal(default.net.state_dict()[w].numpy(), paper.net.state_dict()[w].numpy())
    stage = Pipeline(refiner="tcn", refiner_config={"variant": "paper"}).refiner_stage
    assert stage.model.metadata["path"].endswith("tcn_paper.safetensors")
