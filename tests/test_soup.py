"""Weight soups (`fieldsdk.refiners.soup`, `fieldsdk soup`): averaged parameters of fine-tunes of one source."""

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from fieldsdk import WeightsError
from fieldsdk.cli import cli
from fieldsdk.refiners.features import FeatureConfig, FeatureStats
from fieldsdk.refiners.model import ModelSpec, RefinerModel, TargetStats
from fieldsdk.refiners.soup import save_weight_soup, weight_soup
from fieldsdk.refiners.weights import describe_weights, load_model, save_model

NET = {"channels": 8, "blocks": 1, "head_hidden": 4}


def _spec(arch="tcn", shift=0.0, **kw) -> ModelSpec:
    features = FeatureConfig(pitch=False)
    F = features.size
    return ModelSpec(arch=arch, net=NET if arch == "tcn" else {}, features=features,
                     feature_stats=FeatureStats(mean=list(np.linspace(-1, 1, F) + shift), std=[1.0] * F),
                     target_stats=TargetStats(mean=[0.0] * 3, std=[1.0] * 3), **kw)


def _saved(path, seed, spec=None):
    torch.manual_seed(seed)
    m = RefinerModel.create(spec or _spec())
    save_model(path, m, training={"note": f"seed {seed}"})
    return path


class TestWeightSoup:
    def test_parameters_are_the_weighted_average(self, tmp_path):
        a, b = _saved(tmp_path / "a.safetensors", 0), _saved(tmp_path / "b.safetensors", 1)
        sa, sb = load_model(a).net.state_dict(), load_model(b).net.state_dict()
        equal = weight_soup([a, b]).net.state_dict()
        mixed = weight_soup([a, b], [3, 1]).net.state_dict()
        for k in sa:
            torch.testing.assert_close(equal[k], (sa[k] + sb[k]) / 2)
            torch.testing.assert_close(mixed[k], 0.75 * sa[k] + 0.25 * sb[k])
        assert not torch.equal(equal[k], sa[k])

    def test_a_soup_of_one_model_twice_is_that_model(self, tmp_path):
        a = _saved(tmp_path / "a.safetensors", 0)
        x = torch.randn(2, 41, _spec().features.size)
        mask = torch.ones(2, 41, dtype=torch.bool)
        one, soup = load_model(a), weight_soup([a, a])
        one.net.eval(), soup.net.eval()
        torch.testing.assert_close(soup.net(x, mask), one.net(x, mask))

    def test_the_file_records_its_parts_and_loads(self, tmp_path):
        a, b = _saved(tmp_path / "a.safetensors", 0), _saved(tmp_path / "b.safetensors", 1)
        out = save_weight_soup([a, b], tmp_path / "soup.safetensors", [1, 1], ["first", "second"])
        m = load_model(out)
        soup = m.metadata["training"]["soup"]
        assert soup["weights"] == [0.5, 0.5]
        assert [p["name"] for p in soup["of"]] == ["first", "second"]
        assert [p["training"] for p in soup["of"]] == [{"note": "seed 0"}, {"note": "seed 1"}]
        assert all(len(p["sha256"]) == 64 for p in soup["of"])
        assert any("a weight soup of first x0.5, second x0.5" in line for line in describe_weights(out))

    def test_recorded_defaults_equal_spelt_out_defaults(self, tmp_path):
        a = _saved(tmp_path / "a.safetensors", 0, _spec(initializer_config={}))
        b = _saved(tmp_path / "b.safetensors", 1, _spec(initializer_config={"foot": "image"}))
        weight_soup([a, b])
        c = _saved(tmp_path / "c.safetensors", 2, _spec(initializer_config={"foot": "pose-band"}))
        with pytest.raises(WeightsError, match="initializer_config.foot differs"):
            weight_soup([a, c])

    @pytest.mark.parametrize("other, needle", [
        (dict(arch="mlp"), "its arch differs"),
        (dict(shift=0.5), "its feature_stats.mean differs"),
        (dict(window=21, stride=4), "its stride differs"),
    ])
    def test_files_of_other_models_are_refused(self, tmp_path, other, needle):
        a = _saved(tmp_path / "a.safetensors", 0)
        b = _saved(tmp_path / "b.safetensors", 1, _spec(**other))
        with pytest.raises(WeightsError, match=needle):
            weight_soup([a, b])

    @pytest.mark.parametrize("weights, needle", [([1.0], "2 files"), ([1.0, 0.0], "> 0"),
                                                 ([1.0, float("nan")], "> 0"), ([1.0, float("inf")], "> 0")])
    def test_bad_mixing_weights_are_refused(self, tmp_path, weights, needle):
        a, b = _saved(tmp_path / "a.safetensors", 0), _saved(tmp_path / "b.safetensors", 1)
        with pytest.raises(WeightsError, match=needle):
            weight_soup([a, b], weights)

    def test_one_file_is_not_a_soup(self, tmp_path):
        with pytest.raises(WeightsError, match="at least two"):
            weight_soup([_saved(tmp_path / "a.safetensors", 0)])


class TestSoupCommand:
    def test_writes_the_soup_and_describes_it(self, tmp_path):
        a, b = _saved(tmp_path / "a.safetensors", 0), _saved(tmp_path / "b.safetensors", 1)
        out = tmp_path / "s.safetensors"
        r = CliRunner().invoke(cli, ["soup", f"A={a}", str(b), "--mix", "1,3", "-o", str(out)])
        assert r.exit_code == 0, r.output
        assert "a weight soup of A x0.25, b x0.75" in r.output
        assert load_model(out).metadata["training"]["soup"]["weights"] == [0.25, 0.75]

    @pytest.mark.parametrize("args, needle", [
        (["{a}", "{tmp}/none.safetensors", "-o", "{tmp}/s.safetensors"], "none.safetensors: no such weights file"),
        (["{a}", "{a}", "--mix", "1,x", "-o", "{tmp}/s.safetensors"], "--mix: expected numbers"),
        (["{a}", "{a}", "-o", "{tmp}/s.pt"], "expected a name ending in .safetensors"),
        (["{a}", "-o", "{tmp}/s.safetensors"], "at least two weights files"),
    ])
    def test_errors_are_one_line(self, tmp_path, args, needle):
        a = _saved(tmp_path / "a.safetensors", 0)
        args = [x.format(a=a, tmp=tmp_path) for x in args]
        r = CliRunner().invoke(cli, ["soup", *args])
        assert r.exit_code == 1
        assert needle in r.output and "Traceback" not in r.output
        assert not (tmp_path / "s.safetensors").exists()
