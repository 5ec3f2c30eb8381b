"""``fieldsdk study --cross-family``: the protocol, resumable data, the report's numbers and targets, real data optional."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from fieldsdk.cli import cli
from fieldsdk.core.errors import InputError
from fieldsdk.evaluation.cross_family.study import ensure_dataset, parse_model
from fieldsdk.evaluation.cross_family.protocol import (KINDS, Protocol, default_protocol, find_real_data,
                                                       load_protocol, validate_protocol)
from fieldsdk.evaluation.cross_family.report import MIN_AIRBORNE_PF, TARGETS
from fieldsdk.evaluation.intervals import independent_difference, independent_ratio, ratio_of_means
from fieldsdk.evaluation.paired import player_frame_errors


# -- the protocol -----------------------------------------------------------------------------------
def test_default_protocol_is_the_documented_one():
    p = default_protocol()
    assert p.train.family2d == ["independent", "heatmap"]
    assert p.train.family3d == ["orient-scale", "depth-scale", "orientation"]
    assert p.train.box == ["tight", "padded"]
    assert (p.held_out.family2d, p.held_out.family3d, p.held_out.box, p.held_out.camera, p.held_out.motion,
            p.held_out.observations) == (["drift"], ["bone-bias"], ["broadcast"], ["real"], ["mocap"], ["blind", "blind2"])
    seeds = {s.name: s.seed for s in p.sets}
    assert seeds == {"in-family": 8, "randomised": 12, "drift": 21, "bone-bias": 22, "padded": 23,
                     "all held out + real rigs + mocap": 25, "all held out": 26,
                     "blind + real rigs + mocap": 27, "blind": 28, "blind2 + real rigs + mocap": 29, "blind2": 30,
                     "drift, jumps": 31, "bone-bias, jumps": 32,
                     "broadcast + real rigs + mocap": 25, "broadcast": 41,
                     "all held out + real rigs + mocap, jumps": 35,
                     "drift, twin": 21, "bone-bias, twin": 22, "all held out + real rigs + mocap, twin": 25,
                     "all held out, twin": 26, "blind + real rigs + mocap, twin": 27, "blind, twin": 28,
                     "blind2 + real rigs + mocap, twin": 29, "blind2, twin": 30,
                     "broadcast + real rigs + mocap, twin": 25, "broadcast, twin": 41}
    assert p.reference.name == "in-family"
    assert [s.name for s in p.sets if p.held_out_in(s)] == [
        "drift", "bone-bias", "all held out + real rigs + mocap", "all held out + real rigs + mocap, twin",
        "all held out", "blind + real rigs + mocap", "blind + real rigs + mocap, twin", "blind",
        "blind2 + real rigs + mocap", "blind2 + real rigs + mocap, twin", "blind2",
        "broadcast + real rigs + mocap", "broadcast + real rigs + mocap, twin", "broadcast",
        "drift, jumps", "bone-bias, jumps", "all held out + real rigs + mocap, jumps"]
    blind, twin = next(s for s in p.sets if s.name == "blind"), p.twin(next(s for s in p.sets if s.name == "blind"))
    assert p.noise({k: blind.family(k) for k in KINDS}).model == "blind"
    assert twin.name == "blind, twin" and twin.family("observations") == "families" and not p.held_out_in(twin)
    blind2 = next(s for s in p.sets if s.name == "blind2")
    assert p.noise({k: blind2.family(k) for k in KINDS}).model == "blind2"
    jumps = {s.name: s.jump_rate_per_min for s in p.sets if s.jump_rate_per_min is not None}
    assert jumps == {n: 4.0 for n in seeds if n.endswith(", jumps")}
    for s in p.sets:                    # each airborne set repeats a held-out set's families
        if s.jump_rate_per_min is not None:
            twin = next(t for t in p.sets if t.name == s.name.removesuffix(", jumps"))
            assert {k: s.family(k) for k in KINDS} == {k: twin.family(k) for k in KINDS}
    cfg = p.synth_config({k: p.sets[0].family(k) for k in KINDS}, 60, find_real_data(None), 4.0)
    assert cfg.players.jump_rate_per_min == 4.0
    assert p.synth_config({k: p.sets[0].family(k) for k in KINDS}, 60, find_real_data(None)).players.jump_rate_per_min \
        == 0.25
    assert p.training_families() == {"family2d": "randomise", "family3d": "randomise", "box": "randomise",
                                     "camera": "operator", "motion": "procedural", "observations": "families"}
    assert p.training.seed == 31 and p.training.sequences == 96 and p.training.config == "tcn_finetune"


def test_unknown_family_is_a_clear_error_naming_the_known_ones(tmp_path):
    with pytest.raises(InputError) as exc:
        validate_protocol({"held_out": {"family2d": ["wobble"]}})
    msg = str(exc.value)
    assert "held_out.family2d" in msg and "'wobble'" in msg and "independent, heatmap, drift" in msg
    f = tmp_path / "p.toml"
    f.write_text('[[sets]]\nname = "x"\nseed = 1\nbox = "loose"\n')
    with pytest.raises(InputError, match=r"p\.toml.*box 'loose' is neither a training family \(tight, padded\)"):
        load_protocol(f)
    res = CliRunner().invoke(cli, ["study", "--cross-family", "--out", str(tmp_path / "o"), "--protocol", str(f)])
    assert res.exit_code == 1 and "Traceback" not in res.output and "box 'loose'" in res.output


@pytest.mark.parametrize("data, expected", [
    ({"train": {"family2d": ["drift"]}}, "drift is both a training and a held-out family"),
    ({"train": {"camera": ["operator", "real"]}, "held_out": {"camera": []}}, "exactly one of operator, real"),
    ({"train": {"box": []}}, "needs at least one boxes family"),
    ({"sets": [{"name": "a", "seed": 1, "family2d": "drift"}]}, "needs an in-family set"),
    ({"sets": [{"name": "a", "seed": 1}, {"name": "a", "seed": 2}]}, "the name a is used twice"),
    ({"sets": [{"name": "a", "seed": 1, "camera": "randomise"}]}, "camera 'randomise' is neither"),
    ({"colour": "red"}, "Extra inputs"),
])
def test_protocol_refuses_inconsistent_settings(data, expected):
    with pytest.raises(InputError, match=re.escape(expected)):
        validate_protocol(data)


def test_the_documented_protocol_file_is_valid(tmp_path):
    from fieldsdk.evaluation.cross_family import protocol as module

    f = tmp_path / "p.toml"
    f.write_text(module.__doc__.split("::\n", 1)[1].replace("\n    ", "\n").strip().removesuffix('"""'))
    p = load_protocol(f)
    assert p.train.family2d == ["independent", "drift"] and p.train.box == ["tight"]      # padded held out
    assert p.train.family3d == default_protocol().train.family3d and p.sequences == 4
    assert [p.held_out_in(s) for s in p.sets] == [[], ["family2d=heatmap", "box=padded"], []]    # + its twin
    assert p.sets[2].name == "heatmap + padded, twin" and p.twin(p.sets[1]) is p.sets[2]
    assert p.training.overrides == {"init_weights": "tcn_paper", "optim.epochs": 10}


def test_sets_with_players_of_their_own_proportions():
    """``proportion_sd`` reaches the simulator, the twin keeps it, and the shipped protocol file loads."""
    from pathlib import Path

    p = Protocol(sets=[{"name": "in", "seed": 8},
                       {"name": "bb", "seed": 22, "family3d": "bone-bias", "proportion_sd": 0.03}])
    _, s, twin = p.sets
    assert twin.name == "bb, twin" and twin.proportion_sd == 0.03
    real = find_real_data(None)
    fam = {k: s.family(k) for k in KINDS}
    assert p.synth_config(fam, 60, real, None, s.proportion_sd).players.proportion_sd == 0.03
    assert p.synth_config(fam, 60, real).players.proportion_sd == 0.0
    with pytest.raises(Exception, match="proportion_sd"):
        Protocol(sets=[{"name": "x", "seed": 1, "proportion_sd": 0.5}])     # sd over 0.2
    f = Path(__file__).parents[1] / "benchmarks" / "protocols" / "players_own_proportions.toml"
    q = load_protocol(f)
    assert q.sets and all(t.proportion_sd == 0.03 for t in q.sets)
    seeds = {t.name: t.seed for t in default_protocol().sets}
    for t in q.sets:                    # the default protocol's set of that name, its seed and families
        base = next(b for b in default_protocol().sets if b.name == t.name.removesuffix(", own proportions"))
        assert t.seed == seeds[base.name]
        assert {k: t.family(k) for k in KINDS} == {k: base.family(k) for k in KINDS}


def test_derived_sets_cover_every_held_out_family():
    p = Protocol()
    names = [s.name for s in p.sets]
    assert names == ["in-family", "randomised", "drift", "drift, twin", "bone-bias", "bone-bias, twin", "broadcast",
                     "broadcast, twin", "real", "mocap", "blind", "blind, twin", "blind2", "blind2, twin", "all held out",
                     "all held out, twin"]
    last = p.sets[-2]
    assert [last.family(k) for k in KINDS] == ["drift", "bone-bias", "broadcast", "real", "mocap", "families"]
    assert p.sets[-6].family("observations") == "blind" and p.sets[-5].family("observations") == "families"
    assert p.sets[-4].family("observations") == "blind2" and p.sets[-3].family("observations") == "families"
    plain = [s for s in p.sets if s.twin_of is None]
    assert len({s.seed for s in plain}) == len(plain)
    assert Protocol(twins=False).sets == plain


def test_model_specs():
    m = parse_model("tcn (paper)=tcn:paper")
    assert (m.label, m.refiner, m.config) == ("tcn (paper)", "tcn", {"variant": "paper"})
    assert parse_model("mlp").config == {} and parse_model("mlp").label == "mlp"
    with pytest.raises(InputError, match="shipped variants: paper"):
        parse_model("x=tcn:nonsense")
    for reserved in ("geometry", "skeleton-fit geometry"):
        with pytest.raises(InputError, match="geometry-only row"):
            parse_model(f"{reserved}=tcn")
    m = parse_model("plain paper=tcn:paper@mirror=false,windowing=full")
    assert (m.label, m.refiner, m.config) == ("plain paper", "tcn",
                                              {"mirror": False, "windowing": "full", "variant": "paper"})
    assert parse_model("tcn@mirror=false").config == {"mirror": False}
    with pytest.raises(InputError, match="KEY=VALUE after '@'"):
        parse_model("tcn@mirror")


# -- intervals of two sets ------------------------------------------------------------------------
def test_ratio_and_difference_intervals():
    rng = np.random.default_rng(0)
    c = np.repeat(np.arange(6), 50)
    a = rng.uniform(0.5, 1.5, c.size)
    r = ratio_of_means(a, 2 * a, c)
    assert r.estimate == pytest.approx(2.0) and r.low == pytest.approx(2.0) and r.high == pytest.approx(2.0)
    b = a + 0.3
    d = independent_difference(a, c, b, c + 100)
    assert d.estimate == pytest.approx(0.3) and d.low < 0.3 < d.high    # not paired: the sets vary on their own
    q = independent_ratio(a, c, b, c + 100)
    assert q.estimate == pytest.approx(b.mean() / a.mean()) and q.low < q.estimate < q.high
    sub = ratio_of_means(np.where(c < 3, a, np.nan), np.where(c >= 3, a, np.nan), c)   # disjoint subsets
    assert sub.estimate == pytest.approx(a[c >= 3].mean() / a[c < 3].mean())


# -- resumable data ---------------------------------------------------------------------------------
def test_a_complete_set_is_reused_and_other_settings_regenerate(tmp_path):
    p = default_protocol()
    real = find_real_data(tmp_path / "absent")
    fam = {k: p.sets[2].family(k) for k in KINDS}             # drift
    cfg = p.synth_config(fam, 40, real)
    path = tmp_path / "drift"
    logs: list[str] = []
    assert ensure_dataset(path, cfg, 2, 40, 5, progress=False, log=logs.append) is False
    stamp = {f: f.stat().st_mtime_ns for f in path.rglob("*.npy")}
    assert ensure_dataset(path, cfg, 2, 40, 5, progress=False, log=logs.append) is True
    assert {f: f.stat().st_mtime_ns for f in path.rglob("*.npy")} == stamp and "reused" in logs[-1]
    manifest = json.loads((path / "synth_manifest.json").read_text())
    assert manifest["splits"]["all"]["dir"] == str(path) and not (tmp_path / "drift.partial").exists()
    # a set made before a config field existed (its default reproduces it) is reused; an unknown field is not
    older = json.loads(json.dumps(manifest))
    del older["config"]["noise"]["bias2d_body_rel"]
    (path / "synth_manifest.json").write_text(json.dumps(older))
    assert ensure_dataset(path, cfg, 2, 40, 5, progress=False, log=logs.append) is True
    older["config"]["noise"]["no_such_field"] = 1
    (path / "synth_manifest.json").write_text(json.dumps(older))
    assert ensure_dataset(path, cfg, 2, 40, 5, progress=False, log=logs.append) is False
    assert ensure_dataset(path, cfg, 2, 40, 6, progress=False, log=logs.append) is False     # another seed
    assert "other settings" in logs[-1]
    assert json.loads((path / "synth_manifest.json").read_text())["seed"] == 6
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    with pytest.raises(InputError, match="not a simulated data set"):
        ensure_dataset(foreign, cfg, 2, 40, 5, progress=False, log=logs.append)


def test_real_data_is_found_by_option_or_environment(tmp_path, monkeypatch):
    root = tmp_path / "shared"
    (root / "fifa-light-2026" / "cameras").mkdir(parents=True)
    (root / "fifa-light-2026" / "cameras" / "ARG_CRO_000001.npz").write_bytes(b"")
    monkeypatch.setenv("FIELDSDK_SHARED_DATA", str(root))
    real = find_real_data()
    assert real.cameras is not None and real.motions is None
    assert real.why_not({"camera": "real", "motion": "procedural"}) is None
    why = real.why_not({"camera": "real", "motion": "mocap"})
    assert "no DeepMimic motion-capture clips" in why and "FIELDSDK_SHARED_DATA" in why
    assert find_real_data(tmp_path / "none").cameras is None


# -- the command end to end -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("xfam") / "report"
    absent = out.parent / "no-shared-data"
    res = CliRunner().invoke(cli, ["study", "--cross-family", "--out", str(out), "--quick", "-q", "--n-boot", "50",
                                   "--shared-data", str(absent)])
    assert res.exit_code == 0, res.output
    return out, res.output, json.loads((out / "results.json").read_text())


def _cells(md: str, head: str) -> list[list[str]]:
    """The body cells of the markdown table whose header row starts with ``head``."""
    lines = md.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(f"| {head} |"))
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def _fmt(iv, d=1):
    return f"{iv['estimate']:.{d}f} [{iv['low']:.{d}f}, {iv['high']:.{d}f}]" if iv["estimate"] is not None else "—"


def test_quick_run_writes_the_report_and_skips_real_data_with_a_reason(quick_run):
    out, output, doc = quick_run
    md = (out / "report.md").read_text()
    assert doc["simulated"] and "(simulator data)" in md
    assert set(doc["sets"]) == {"in-family", "randomised", "drift", "bone-bias", "padded", "all held out",
                                "drift, jumps", "bone-bias, jumps", "drift, twin", "bone-bias, twin",
                                "all held out, twin", "blind", "blind, twin", "blind2", "blind2, twin", "broadcast",
                                "broadcast, twin"}
    assert doc["sets"]["broadcast"]["held_out"] == ["box=broadcast"]
    assert doc["sets"]["blind"]["held_out"] == ["observations=blind"] and doc["sets"]["blind"]["twin"] == "blind, twin"
    assert json.loads((out / "data" / "blind" / "synth_manifest.json").read_text())["config"]["noise"]["model"] == \
        "blind"
    assert doc["sets"]["drift"]["twin"] == "drift, twin" and doc["sets"]["drift, twin"]["twin_of"] == "drift"
    assert doc["sets"]["drift, twin"]["families"]["family2d"] == "independent"
    assert doc["sets"]["all held out, twin"]["families"]["box"] == "padded"      # a training family: kept
    assert set(doc["skipped"]) == {"all held out + real rigs + mocap", "all held out + real rigs + mocap, jumps",
                                   "all held out + real rigs + mocap, twin", "blind + real rigs + mocap",
                                   "blind + real rigs + mocap, twin", "blind2 + real rigs + mocap",
                                   "blind2 + real rigs + mocap, twin", "broadcast + real rigs + mocap",
                                   "broadcast + real rigs + mocap, twin"}
    assert doc["sets"]["drift, jumps"]["jump_rate_per_min"] == 4.0 and doc["sets"]["drift"]["jump_rate_per_min"] is None
    manifest = json.loads((out / "data" / "drift-jumps" / "synth_manifest.json").read_text())
    assert manifest["config"]["players"]["jump_rate_per_min"] == 4.0
    assert "4 jumps/player-min" in md
    why = doc["skipped"]["all held out + real rigs + mocap"]
    assert "no real FIFA camera files" in why and "no-shared-data" in why and "FIELDSDK_SHARED_DATA" in why
    assert "**skipped**" in md and "skipped" in output
    assert doc["models"]["trained"]["trained"] and (out / "runs" / "trained" / "model.safetensors").is_file()
    assert doc["smoothers"] == ["none", "rts"]
    assert (out / "figures" / "cross_family.png").stat().st_size > 1000 and "figures/cross_family.png" in md
    assert "data:image/png;base64," in (out / "report.html").read_text()


def test_report_numbers_equal_recomputation_from_the_json(quick_run):
    out, _, doc = quick_run
    md = (out / "report.md").read_text()
    rows = {(r["set"], r["pipeline"]): r for r in doc["rows"]}
    assert len(rows) == 17 * 3 * 2          # geometry, skeleton-fit geometry, trained; none and rts
    table = _cells(md, "set | pipeline | root error cm")
    assert len(table) == len(rows)
    for cells in table:
        r = rows[(cells[0].removesuffix(" *"), cells[1])]
        assert cells[2] == _fmt(r["root_cm"]) and cells[6] == _fmt(r["depth_bias_cm"])
        assert cells[7] == _fmt(r["lateral_bias_cm"]) and cells[3] == _fmt(r["ratio_geometry"], 2)
        assert cells[4] == _fmt(r["ratio_in_family"], 2) and cells[10] == _fmt(r["airborne_ratio"], 2)
        assert cells[5] == (_fmt(r["ratio_twin"], 2) if r["ratio_twin"] else "—")
        assert cells[8] == _fmt(r["airborne_cm"]) and cells[9] == _fmt(r["grounded_cm"])
        assert cells[11] == f"{r['player_frames']:,}"
    ref = doc["reference_set"]
    for (s, pipe), r in rows.items():
        geo = rows[(s, "geometry + none")]["root_cm"]["estimate"]
        assert r["ratio_geometry"]["estimate"] == pytest.approx(r["root_cm"]["estimate"] / geo)
        assert r["ratio_in_family"]["estimate"] == pytest.approx(r["root_cm"]["estimate"] /
                                                                 rows[(ref, pipe)]["root_cm"]["estimate"])
        assert r["root_cm"]["low"] <= r["root_cm"]["estimate"] <= r["root_cm"]["high"]
    for d in doc["differences"]:
        if d["kind"] == "out-of-family - in-family":
            a, b = (rows[(ref, d["a"].split(" on ")[0])], rows[(d["set"], d["b"].split(" on ")[0])])
            assert d["difference_cm"]["estimate"] == pytest.approx(b["root_cm"]["estimate"] - a["root_cm"]["estimate"])
    # and the JSON against the per player-frame errors recomputed from the data on disk
    e = player_frame_errors(out / "data" / "in-family", {"geometry": ("none", {})}, progress=False)
    assert rows[("in-family", "geometry + none")]["root_cm"]["estimate"] == \
        pytest.approx(100 * np.nanmean(e[("geometry", "none")].root))
    f = player_frame_errors(out / "data" / "in-family", {"g": ("none", {})}, {"rts": ("rts", {})},
                            initializers={"g": "skeleton-fit"}, progress=False)
    assert rows[("in-family", "skeleton-fit geometry + rts")]["root_cm"]["estimate"] == \
        pytest.approx(100 * np.nanmean(f[("g", "rts")].root))
    # the twin: the same clips, paired player-frame by player-frame
    d = player_frame_errors(out / "data" / "drift", {"g": ("none", {})}, progress=False)[("g", "none")]
    t = player_frame_errors(out / "data" / "drift-twin", {"g": ("none", {})}, progress=False)[("g", "none")]
    assert np.array_equal(d.airborne, t.airborne) and np.array_equal(d.cluster, t.cluster)
    both = np.isfinite(d.root) & np.isfinite(t.root)
    r = rows[("drift", "geometry + none")]
    assert r["twin_paired"] is True and r["ratio_twin"]["estimate"] == pytest.approx(d.root[both].mean()
                                                                                       / t.root[both].mean())
    assert rows[("padded", "geometry + none")]["ratio_twin"] is None          # no held-out family: no twin
    dt = next(x for x in doc["differences"] if x["kind"] == "held-out families - twin" and x["set"] == "drift"
              and x["b"] == "geometry + none on drift")
    assert dt["paired"] and dt["difference_cm"]["estimate"] == pytest.approx(100 * (d.root[both] - t.root[both]).mean())


def test_targets_follow_from_the_numbers(quick_run):
    out, _, doc = quick_run
    rows = {(r["set"], r["pipeline"]): r for r in doc["rows"]}
    oof = [n for n, s in doc["sets"].items() if s["out_of_family"]]
    assert oof == ["drift", "bone-bias", "all held out", "blind", "blind2", "broadcast", "drift, jumps",
                   "bone-bias, jumps"]
    air_sets, oof = oof, ["drift", "bone-bias", "all held out", "blind", "blind2", "broadcast"]   # the jump sets serve the airborne target only
    pipe = "trained + rts"
    expect = {
        "oof_vs_geometry": all(rows[(n, pipe)]["ratio_geometry"]["estimate"] <= 0.30 for n in oof),
        "oof_vs_in_family": all(rows[(n, pipe)]["ratio_in_family"]["estimate"] <= 1.3 for n in oof),
        "oof_vs_twin": all(rows[(n, pipe)]["ratio_twin"]["estimate"] <= 1.3 for n in oof),
        "oof_vs_smoothed_geometry": all(
            d["difference_cm"]["estimate"] <= 0 for d in doc["differences"]
            if d["kind"] == "model - smoothed geometry" and d["b"] == pipe and d["set"] in oof),
        "oof_vs_smoothed_fit": all(
            d["difference_cm"]["estimate"] <= 0 for d in doc["differences"]
            if d["kind"] == "model - smoothed skeleton-fit geometry" and d["b"] == pipe and d["set"] in oof),
        "in_family_cm": rows[("in-family", pipe)]["root_cm"]["estimate"] <= 8.0,
    }
    enough = [n for n in air_sets if rows[(n, pipe)]["airborne_ratio"]["estimate"] is not None
              and rows[(n, pipe)]["airborne_player_frames"] >= MIN_AIRBORNE_PF]
    air = [rows[(n, pipe)]["airborne_ratio"]["estimate"] for n in enough]
    expect["oof_airborne"] = all(a <= 1.5 for a in air) if air else None
    got = {t["target"]: t["reached"] for t in doc["targets"] if t["pipeline"] == pipe}
    assert got == expect and set(got) == set(TARGETS)
    airborne = next(t for t in doc["targets"] if t["pipeline"] == pipe and t["target"] == "oof_airborne")
    assert set(airborne["too_few"]) == set(air_sets) - set(enough)
    for t in doc["targets"]:
        assert set(t["measured"]) <= set(enough if t["target"] == "oof_airborne" else
                                         oof if t["target"] != "in_family_cm" else ["in-family"])
    assert all(airborne["too_few"][n] == rows[(n, pipe)]["airborne_player_frames"] for n in airborne["too_few"])
    md_rows = [c for c in _cells((out / "report.md").read_text(), "pipeline | target") if c[0] == pipe]
    assert len(md_rows) == len(TARGETS)
    for cells, t in zip(md_rows, [t for t in doc["targets"] if t["pipeline"] == pipe]):
        assert cells[3].startswith({True: "yes", False: "no", None: "—"}[t["reached"]])


def test_a_second_run_reuses_data_and_training(quick_run):
    out, _, doc = quick_run
    res = CliRunner().invoke(cli, ["study", "--cross-family", "--out", str(out), "--quick", "-q", "--n-boot", "50",
                                   "--shared-data", str(out.parent / "no-shared-data")])
    assert res.exit_code == 0, res.output
    again = json.loads((out / "results.json").read_text())
    assert all(s["reused"] for s in again["sets"].values()) and again["models"]["trained"]["training"]["reused"]
    assert again["rows"] == doc["rows"]
    res = CliRunner().invoke(cli, ["study", "--cross-family", "--out", str(out), "--quick", "-q", "--n-boot", "50",
                                   "--shared-data", str(out.parent / "no-shared-data"), "--train-set", "optim.lr=1e-4",
                                   "--sequences", "1"])
    assert res.exit_code == 0, res.output
    third = json.loads((out / "results.json").read_text())
    t = third["models"]["trained"]["training"]
    assert not t["reused"] and t["data_reused"] and t["overrides"]["optim.lr"] == 1e-4   # another config: trained anew
    assert not any(s["reused"] for s in third["sets"].values())                          # other sizes: simulated anew
    assert {s["sequences"] for s in third["sets"].values()} == {1}


@pytest.mark.realdata
def test_real_data_sets_run_when_present(tmp_path, shared_data):
    if find_real_data(shared_data).why_not({"camera": "real", "motion": "mocap"}):
        pytest.skip(f"real cameras or motion capture missing under {shared_data}")
    p = tmp_path / "p.toml"
    p.write_text('[[sets]]\nname = "in-family"\nseed = 1\n[[sets]]\nname = "real"\nseed = 2\ncamera = "real"\n'
                 'motion = "mocap"\n')
    res = CliRunner().invoke(cli, ["study", "--cross-family", "--out", str(tmp_path / "o"), "--quick", "-q",
                                   "--n-boot", "20", "--protocol", str(p), "--model", "tcn=tcn",
                                   "--shared-data", str(shared_data)])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "o" / "results.json").read_text())
    assert doc["sets"]["real"]["held_out"] == ["camera=real", "motion=mocap"] and not doc["skipped"]


@pytest.mark.parametrize("sets, expected", [
    ('[[sets]]\nname = "Train"\nseed = 1\n', "share the directory train/ with the training set"),
    ('[[sets]]\nname = "a b"\nseed = 1\n[[sets]]\nname = "a-b"\nseed = 2\n', "with set 'a b'"),
    ('[[sets]]\nname = "real"\nseed = 1\ncamera = "real"\n[held_out]\ncamera = []\n[train]\ncamera = ["real"]\n',
     "the in-family reference set 'real' cannot be made here: no real FIFA camera files"),
])
def test_sets_that_cannot_be_made_are_refused_before_any_work(tmp_path, sets, expected):
    p = tmp_path / "p.toml"
    p.write_text(sets)
    res = CliRunner().invoke(cli, ["study", "--cross-family", "--out", str(tmp_path / "o"), "--protocol", str(p),
                                   "--model", "tcn", "--shared-data", str(tmp_path / "absent"), "-q"])
    assert res.exit_code == 1 and expected in res.output and "Traceback" not in res.output, res.output
    assert not (tmp_path / "o").exists()


def test_cli_refuses_mixed_options(tmp_path):
    r = CliRunner()
    res = r.invoke(cli, ["study", "--cross-family", str(tmp_path), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "give --data DIR instead of DATA_ROOT" in res.output
    res = r.invoke(cli, ["study", "--cross-family", "--out", str(tmp_path / "o"), "--reuse"])
    assert res.exit_code == 2 and "does not take --reuse" in res.output
    res = r.invoke(cli, ["study", str(tmp_path), "--out", str(tmp_path / "o"), "--model", "tcn"])
    assert res.exit_code == 2 and "--model needs --cross-family" in res.output
    res = r.invoke(cli, ["study", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "DATA_ROOT" in res.output
    res = r.invoke(cli, ["study", "--cross-family", "--out", str(tmp_path / "o"), "--model", "x=nosuch", "-q"])
    assert res.exit_code == 1 and "model 'x'" in res.output and "Traceback" not in res.output
    res = r.invoke(cli, ["study", "--cross-family", "--out", str(tmp_path / "o"), "--quick", "-q",
                         "--train-set", "optim.epochs=abc", "--shared-data", str(tmp_path / "absent")])
    assert res.exit_code == 1 and "field 'optim.epochs'" in res.output and not (tmp_path / "o").exists()


def test_a_twin_pairs_only_the_same_player_frames():
    from fieldsdk.evaluation.cross_family.report import _vs_twin, pairable
    from fieldsdk.evaluation.paired import Errors

    rng = np.random.default_rng(0)
    c = np.repeat(np.array(["a", "b", "c", "d"], dtype=object), 50)
    air = np.zeros(200, bool)
    t = Errors(rng.uniform(0.05, 0.15, 200), *(np.zeros(200),) * 2, air, c)
    root = t.root * 1.2
    root[:10] = np.nan                              # frames the held-out set does not answer
    e = Errors(root, *(np.zeros(200),) * 2, air, c)
    assert pairable(t, e)
    ratio, diff, paired = _vs_twin(t, e, 200)
    assert paired and ratio.estimate == pytest.approx(1.2) and ratio.low == pytest.approx(1.2)   # exact pairs
    assert diff.estimate == pytest.approx(0.2 * t.root[10:].mean())
    other = Errors(root[:150], *(np.zeros(150),) * 2, air[:150], c[:150])    # other clips: unpaired
    assert not pairable(t, other)
    r2, _, paired2 = _vs_twin(t, other, 200)
    assert not paired2 and r2.estimate == pytest.approx(np.nanmean(root[:150]) / t.root.mean())
