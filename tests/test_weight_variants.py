"""Shipped weights by name: ``refiner_config={"variant": ...}`` picks ``shipped/{arch}_{variant}``."""

from __future__ import annotations

import pytest

from fieldsdk import PluginError
from fieldsdk.refiners.weights import WEIGHTS_DIR, default_weights_path, shipped_variants
from fieldsdk_plugins.refiners import TCNRefiner


def test_variant_paths():
    assert default_weights_path("tcn") == WEIGHTS_DIR / "tcn.safetensors"
    assert default_weights_path("tcn", "paper") == WEIGHTS_DIR / "tcn_paper.safetensors"


def test_every_listed_variant_loads():
    for v in shipped_variants("tcn"):
        assert TCNRefiner({"variant": v}).model.num_parameters() > 0


def test_unknown_variant_is_a_clear_error():
    with pytest.raises(PluginError, match="no shipped weights variant 'nope'"):
        TCNRefiner({"variant": "nope"}).model


@pytest.mark.parametrize("arch", ["mlp", "tcn", "transformer"])
def test_the_paper_recipe_ships_beside_the_generalised_default(arch):
    """Issue 11: the defaults are the generalised weights (no pitch landmarks); the paper's study
    measures the paper-recipe weights, which keep every feature group."""
    from fieldsdk.evaluation.paper_study import paper_weights_path
    from fieldsdk.refiners.weights import load_model

    assert "paper" in shipped_variants(arch)
    assert paper_weights_path(arch) == default_weights_path(arch, "paper")
    default = load_model(default_weights_path(arch), arch)
    paper = load_model(paper_weights_path(arch), arch)
    assert not default.spec.features.pitch and paper.spec.features.pitch


def test_files_mistaken_for_weights_say_what_they_are(tmp_path):
    import pickle

    import torch

    from fieldsdk.core.errors import WeightsError
    from fieldsdk.refiners.weights import load_tensors

    torch.save({"a": torch.zeros(2)}, tmp_path / "m.pt")
    (tmp_path / "m.pkl").write_bytes(pickle.dumps({"a": 1}))
    for name, said in (("m.pt", "a zip archive, as torch.save writes"), ("m.pkl", "a pickle")):
        with pytest.raises(WeightsError, match=f"{said}: fieldsdk never unpickles"):
            load_tensors(tmp_path / name)
    with pytest.raises(WeightsError, match="is a directory; expected a .safetensors"):
        load_tensors(tmp_path)
    with pytest.raises(WeightsError, match="no weights file given"):
        load_tensors("")


def test_what_can_be_checked_without_loading_is_checked_when_the_pipeline_is_built(tmp_path):
    from fieldsdk import Pipeline
    from fieldsdk.core.errors import PluginError, WeightsError

    with pytest.raises(WeightsError, match="no such weights file"):
        Pipeline(refiner="tcn", refiner_config={"weights": str(tmp_path / "missing.safetensors")})
    with pytest.raises(PluginError, match="no shipped weights variant 'nope'"):
        Pipeline(refiner="tcn", refiner_config={"variant": "nope"})
    with pytest.raises(PluginError, match="windowing 'full' is not available for the transformer"):
        Pipeline(refiner="transformer", refiner_config={"windowing": "full"})
