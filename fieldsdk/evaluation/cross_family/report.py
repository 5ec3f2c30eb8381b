"""The cross-family report: in-family vs out-of-family error, paired intervals, per-axis bias, issue 11's targets.

:func:`summarize` turns :class:`~fieldsdk.evaluation.cross_family.study.CrossFamilyResults` into
one JSON-able document of numbers (every interval a 95 % sequence-cluster bootstrap, in
cm; ratios unitless); :func:`targets` reads issue 11's targets off that document's numbers,
and :func:`write_cross_family_report` renders the document, and only it, to
``report.md``, ``report.html``, ``figures/cross_family.png`` (with the ``plot`` extra) and
``results.json`` — so every number in the report can be recomputed from the JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fieldsdk.evaluation.cross_family.study import GEOMETRIES, GEOMETRY, GEOMETRY_FIT, CrossFamilyResults
from fieldsdk.evaluation.cross_family.protocol import KIND_LABELS, KINDS
from fieldsdk.evaluation.figures import cross_family_figure
from fieldsdk.evaluation.intervals import (Interval, cluster_bootstrap_mean, independent_difference,
                                           independent_ratio, paired_difference, ratio_of_means)
from fieldsdk.evaluation.report import Report
from fieldsdk.evaluation.study_report import machine
from fieldsdk.io.atomic import atomic_path

#: issue 11's targets: key -> (what, threshold); each is read off the primary pipeline of each model
TARGETS = {
    "oof_vs_geometry": ("out-of-family root error ≤ 0.30 × geometry only", 0.30),
    "oof_vs_in_family": ("out-of-family root error ≤ 1.3 × in-family", 1.3),
    "oof_vs_twin": ("out-of-family root error ≤ 1.3 × its in-family twin (the same clips with training 2D, 3D "
                    "and box families; paired)", 1.3),
    "oof_vs_smoothed_geometry": ("no out-of-family set worse than smoothed geometry (paired difference ≤ 0 cm)", 0.0),
    "oof_vs_smoothed_fit": ("beyond issue 11: no out-of-family set worse than smoothed skeleton-fit geometry "
                            "(the stronger geometry; paired difference ≤ 0 cm)", 0.0),
    "oof_airborne": ("out-of-family airborne error ≤ 1.5 × grounded", 1.5),
    "in_family_cm": ("in-family root error ≤ 8 cm", 8.0),
}
#: the airborne target is read only on sets with at least this many airborne player-frames: with
#: the simulator's 0.25 jumps per player-minute a 6-clip set has 19-137 of them, a handful of
#: flights, and intervals such as [0.70, 2.57] that judge nothing (the airborne sets have 550-750)
MIN_AIRBORNE_PF = 300
#: decimals of each target's measured numbers (cm: 1, ratios: 2)
DIGITS = {"oof_vs_geometry": 2, "oof_vs_in_family": 2, "oof_vs_twin": 2, "oof_vs_smoothed_geometry": 1,
          "oof_vs_smoothed_fit": 1,
          "oof_airborne": 2, "in_family_cm": 1}


def _iv(iv: Interval, scale: float = 1.0) -> dict[str, float | None]:
    def num(x: float) -> float | None:
        return None if x != x else float(x) * scale
    return {"estimate": num(iv.estimate), "low": num(iv.low), "high": num(iv.high)}


def pipeline_name(model: str, smoother: str) -> str:
    return f"{model} + {smoother}"


def primary_smoother(smoothers: list[str]) -> str:
    """The smoother of the pipeline the targets are read on: ``rts`` (fieldsdk run's default) if run, else the last."""
    return "rts" if "rts" in smoothers else smoothers[-1]


def _masked(v: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.where(mask, v, np.nan)


def pairable(a, b) -> bool:
    """Whether two sets' :class:`~fieldsdk.evaluation.paired.Errors` hold the same player-frames in the same order
    (the same clips: same shape, sequences and airborne frames), so that they pair element by element."""
    return (a.root.shape == b.root.shape and np.array_equal(a.cluster, b.cluster)
            and np.array_equal(a.airborne, b.airborne))


def _vs_twin(t, e, n_boot: int) -> tuple[Interval, Interval, bool]:
    """``mean(e) / mean(t)`` and ``mean(e) − mean(t)`` on the player-frames both answer (paired where
    :func:`pairable`, else each set resampled on its own), and whether they were paired."""
    if pairable(t, e):
        both = np.isfinite(t.root) & np.isfinite(e.root)
        a, b = _masked(t.root, both), _masked(e.root, both)
        return (ratio_of_means(a, b, e.cluster, n_boot=n_boot), paired_difference(a, b, e.cluster, n_boot=n_boot),
                True)
    return (independent_ratio(t.root, t.cluster, e.root, e.cluster, n_boot=n_boot),
            independent_difference(t.root, t.cluster, e.root, e.cluster, n_boot=n_boot), False)


def summarize(res: CrossFamilyResults) -> dict[str, Any]:
    """Every number of the report (see the module docstring)."""
    n_boot = res.plan.n_boot
    p = res.protocol
    ref_name = p.reference.name
    ref = res.sets[ref_name].errors
    primary = primary_smoother(res.smoothers)
    rows, diffs = [], []
    sets_doc = {}
    for name, sr in res.sets.items():
        geo = sr.errors[(GEOMETRY, "none")]
        oof = bool(sr.held_out)
        n, frames = p.size(sr.set)
        tw = p.twin(sr.set)
        twin = res.sets.get(tw.name) if tw is not None else None
        sets_doc[name] = {"families": sr.families, "held_out": sr.held_out, "out_of_family": oof, "seed": sr.set.seed,
                          "jump_rate_per_min": sr.set.jump_rate_per_min, "proportion_sd": sr.set.proportion_sd,
                          "twin_of": sr.set.twin_of,
                          "twin": twin.set.name if twin is not None else None,
                          "sequences": n, "frames": frames, "dir": str(sr.dir), "reused": sr.reused,
                          "player_frames": int(np.isfinite(geo.root).sum()),
                          "airborne_player_frames": int((np.isfinite(geo.root) & geo.airborne).sum())}
        for (m, s), e in sr.errors.items():
            c = e.cluster
            r_in = (Interval(1.0, 1.0, 1.0) if name == ref_name else
                    independent_ratio(ref[(m, s)].root, ref[(m, s)].cluster, e.root, c, n_boot=n_boot))
            r_twin, paired_twin = None, None
            if twin is not None:
                r_twin, d_twin, paired_twin = _vs_twin(twin.errors[(m, s)], e, n_boot)
                diffs.append({"set": name, "kind": "held-out families - twin", "a": f"{pipeline_name(m, s)} on {tw.name}",
                              "b": f"{pipeline_name(m, s)} on {name}", "out_of_family": oof, "paired": paired_twin,
                              "difference_cm": _iv(d_twin, 100)})
            rows.append({
                "set": name, "model": m, "smoother": s, "pipeline": pipeline_name(m, s), "out_of_family": oof,
                "root_cm": _iv(cluster_bootstrap_mean(e.root, c, n_boot=n_boot).nonnegative(), 100),
                "ratio_geometry": _iv(ratio_of_means(geo.root, e.root, c, n_boot=n_boot).nonnegative()),
                "ratio_in_family": _iv(r_in.nonnegative()),
                "ratio_twin": _iv(r_twin.nonnegative()) if r_twin is not None else None, "twin_paired": paired_twin,
                "depth_bias_cm": _iv(cluster_bootstrap_mean(e.depth, c, n_boot=n_boot), 100),
                "lateral_bias_cm": _iv(cluster_bootstrap_mean(e.lateral, c, n_boot=n_boot), 100),
                "airborne_cm": _iv(cluster_bootstrap_mean(_masked(e.root, e.airborne), c, n_boot=n_boot).nonnegative(), 100),
                "grounded_cm": _iv(cluster_bootstrap_mean(_masked(e.root, ~e.airborne), c, n_boot=n_boot).nonnegative(),
                                   100),
                "airborne_ratio": _iv(ratio_of_means(_masked(e.root, ~e.airborne), _masked(e.root, e.airborne), c,
                                                     n_boot=n_boot).nonnegative()),
                "player_frames": int(np.isfinite(e.root).sum()),
                "airborne_player_frames": int((np.isfinite(e.root) & e.airborne).sum())})

        def diff(kind: str, a: tuple[str, str], b: tuple[str, str], iv: Interval) -> None:
            diffs.append({"set": name, "kind": kind, "a": pipeline_name(*a), "b": pipeline_name(*b),
                          "out_of_family": oof, "difference_cm": _iv(iv, 100)})

        models = list(dict.fromkeys(m for m, _ in sr.errors))
        for m in models:
            for s in res.smoothers[1:]:
                diff("smoother - none", (m, "none"), (m, s), paired_difference(
                    sr.errors[(m, "none")].root, sr.errors[(m, s)].root, geo.cluster, n_boot=n_boot))
            if m in GEOMETRIES:
                continue
            for s in res.smoothers:
                for g, kind in ((GEOMETRY, "model - smoothed geometry"),
                                (GEOMETRY_FIT, "model - smoothed skeleton-fit geometry")):
                    if (g, primary) in sr.errors:
                        a, b = sr.errors[(g, primary)], sr.errors[(m, s)]
                        diff(kind, (g, primary), (m, s), paired_difference(a.root, b.root, geo.cluster, n_boot=n_boot))
        if oof:
            for key, e in sr.errors.items():
                a = ref[key]
                diffs.append({"set": name, "kind": "out-of-family - in-family",
                              "a": f"{pipeline_name(*key)} on {ref_name}",
                              "b": f"{pipeline_name(*key)} on {name}", "out_of_family": True,
                              "difference_cm": _iv(independent_difference(a.root, a.cluster, e.root, e.cluster,
                                                                          n_boot=n_boot), 100)})
    doc = {"title": "fieldsdk study --cross-family (simulator data)", "simulated": True,
           "protocol": json.loads(p.model_dump_json()), "reference_set": ref_name, "primary_smoother": primary,
           "sets": sets_doc, "skipped": res.skipped, "models": res.models, "smoothers": res.smoothers,
           "rows": rows, "differences": diffs,
           "real_data": {"root": str(res.real.root), "cameras": str(res.real.cameras) if res.real.cameras else None,
                         "motions": str(res.real.motions) if res.real.motions else None, "missing": res.real.missing},
           "provenance": {"command": res.plan.command, "commit": res.plan.commit, "n_boot": n_boot,
                          "quick": res.plan.quick, "data": str(res.plan.data_dir), "timings": res.timings,
                          "machine": machine()}}
    doc["targets"] = targets(doc)
    return doc


# -- the targets, read off the numbers ---------------------------------------------------------------
def _row(doc: dict[str, Any], set_name: str, pipeline: str) -> dict[str, Any]:
    return next(r for r in doc["rows"] if r["set"] == set_name and r["pipeline"] == pipeline)


def _airborne_set(s: dict[str, Any]) -> bool:
    """Whether a set of ``doc["sets"]`` is an airborne set (a jump rate of its own)."""
    return s.get("jump_rate_per_min") is not None


def _held_out_test_set(s: dict[str, Any]) -> bool:
    """Whether a set of ``doc["sets"]`` is an out-of-family test set (a twin is a reference, not one)."""
    return s["out_of_family"] and s.get("twin_of") is None


def targets(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 11's targets for each model's primary pipeline, reached or not, from ``doc``'s numbers only.

    ``reached``: every measured set's estimate meets the threshold (None: nothing measured);
    ``clear``: every interval lies entirely on the threshold's good side. The airborne target is
    read on out-of-family sets with at least :data:`MIN_AIRBORNE_PF` airborne player-frames
    (``too_few`` names the others), the rest on the out-of-family sets without a jump rate of
    their own.
    """
    primary = doc["primary_smoother"]
    oof = [n for n, s in doc["sets"].items() if _held_out_test_set(s)]
    # the airborne sets (a jump rate of their own) are harder by design, with no in-family twin:
    # they serve the airborne target; the others are read on the protocol's ordinary sets
    ordinary = [n for n in oof if not _airborne_set(doc["sets"][n])]
    models = [m for m in dict.fromkeys(r["model"] for r in doc["rows"]) if m not in GEOMETRIES]
    out = []
    for m in models:
        pipe = pipeline_name(m, primary)
        smoothed_geo, smoothed_fit = pipeline_name(GEOMETRY, primary), pipeline_name(GEOMETRY_FIT, primary)
        row = {n: _row(doc, n, pipe) for n in oof}
        measured: dict[str, dict[str, dict]] = {
            "oof_vs_geometry": {n: row[n]["ratio_geometry"] for n in ordinary},
            "oof_vs_in_family": {n: row[n]["ratio_in_family"] for n in ordinary},
            "oof_vs_twin": {n: row[n]["ratio_twin"] for n in ordinary if row[n].get("ratio_twin") is not None},
            "oof_vs_smoothed_geometry": {
                d["set"]: d["difference_cm"] for d in doc["differences"]
                if d["kind"] == "model - smoothed geometry" and d["b"] == pipe and d["a"] == smoothed_geo
                and d["set"] in ordinary},
            "oof_vs_smoothed_fit": {
                d["set"]: d["difference_cm"] for d in doc["differences"]
                if d["kind"] == "model - smoothed skeleton-fit geometry" and d["b"] == pipe and d["a"] == smoothed_fit
                and d["set"] in ordinary},
            "oof_airborne": {n: row[n]["airborne_ratio"] for n in oof
                             if row[n]["airborne_ratio"]["estimate"] is not None
                             and row[n]["airborne_player_frames"] >= MIN_AIRBORNE_PF},
            "in_family_cm": {doc["reference_set"]: _row(doc, doc["reference_set"], pipe)["root_cm"]},
        }
        for key, (what, threshold) in TARGETS.items():
            ivs = measured[key]
            failing = [n for n, iv in ivs.items() if not iv["estimate"] <= threshold]
            clear = [iv["high"] is not None and iv["high"] <= threshold for iv in ivs.values()]
            too_few = ({n: row[n]["airborne_player_frames"] for n in oof if n not in ivs}
                       if key == "oof_airborne" else {})
            out.append({"model": m, "pipeline": pipe, "target": key, "what": what, "threshold": threshold,
                        "measured": ivs, "reached": (not failing) if ivs else None,
                        "clear": all(clear) if ivs else None, "failing": failing, "too_few": too_few})
    return out


# -- rendering -----------------------------------------------------------------------------------
def _f(iv: dict[str, float | None] | None, d: int = 1) -> str:
    if iv is None or iv["estimate"] is None:
        return "—"
    if iv["low"] is None or iv["high"] is None:
        return f"{iv['estimate']:.{d}f}"
    return f"{iv['estimate']:.{d}f} [{iv['low']:.{d}f}, {iv['high']:.{d}f}]"


def _n(x: float | None, d: int = 2) -> str:
    return "—" if x is None else f"{x:.{d}f}"


def _yes_no(t: dict[str, Any]) -> str:
    few = t.get("too_few") or {}
    note = (f"; not read on {', '.join(f'{n} ({c} airborne pf)' for n, c in few.items())}: "
            f"fewer than {MIN_AIRBORNE_PF} airborne player-frames" if few else "")
    if t["reached"] is None:
        return "— (no set measured)" + note
    if t["reached"]:
        return "yes" + (" (every interval too)" if t["clear"] else " (not every interval)") + note
    return "no: " + ", ".join(t["failing"]) + note


def render(doc: dict[str, Any], figure: str | None = None) -> Report:
    """The report of a :func:`summarize` document (``figure``: its PNG beside the report)."""
    r = Report(doc["title"])
    prot, ref = doc["protocol"], doc["reference_set"]
    r.p("**Simulator data** (`fieldsdk synth`), not real footage. Each set fixes one observation-model family "
        "per kind; a set is **out-of-family** when any of its families is held out of training. Intervals: 95 % "
        "sequence-cluster bootstrap (paired within a set; the two sets of an in-family vs out-of-family "
        f"comparison are resampled each on its own). `/ geometry`: against geometry only (`ray-ground`, no "
        f"smoother) on the same set (the `{GEOMETRY_FIT}` rows: the whole skeleton fitted to its rays, "
        f"`--initializer skeleton-fit`, the stronger geometry); `/ in-family`: the same pipeline on `{ref}`; `/ twin`: the same pipeline on "
        "the set's in-family twin — the same clips (seed, camera, motion) with training 2D, 3D and box families — "
        "paired player-frame by player-frame: what the held-out observation families cost, and nothing else.")
    r.h(2, "Protocol")
    r.table(["kind", "training families", "held out"],
            [[KIND_LABELS[k], ", ".join(prot["train"][k]), ", ".join(prot["held_out"][k]) or "—"] for k in KINDS])
    r.table(["set", "families", "held out", "clips × frames", "seed", "player-frames", "airborne pf"],
            [[n, ", ".join(f"{k}={v}" for k, v in s["families"].items())
              + (f", {s['jump_rate_per_min']:g} jumps/player-min" if _airborne_set(s) else "")
              + (f", own proportions sd {s['proportion_sd']:g}" if s.get("proportion_sd") is not None else ""),
              (", ".join(s["held_out"]) or "— (in-family)") + (f"; twin of {s['twin_of']}" if s.get("twin_of") else ""),
              f"{s['sequences']} × {s['frames']}", str(s["seed"]),
              f"{s['player_frames']:,}", str(s["airborne_player_frames"])] for n, s in doc["sets"].items()])
    for n, why in doc["skipped"].items():
        r.p(f"Set `{n}` **skipped**: {why}.")
    r.h(2, "Targets (issue 11)")
    if doc["targets"]:
        jumps = [n for n, s in doc["sets"].items() if s["out_of_family"] and _airborne_set(s)]
        r.p(f"Read off the numbers below for each model with the `{doc['primary_smoother']}` smoother; out-of-family "
            f"sets: {', '.join(n for n, s in doc['sets'].items() if _held_out_test_set(s)) or 'none'}."
            " The twins are references, not test sets."
            + (f" The airborne sets ({', '.join(jumps)}: more jumps than the simulator's default) serve the "
               f"airborne target only, which is read on sets with at least {MIN_AIRBORNE_PF} airborne "
               "player-frames." if jumps else ""))
        r.table(["pipeline", "target", "measured", "reached"],
                [[t["pipeline"], t["what"], "; ".join(f"{n} {_f(iv, DIGITS[t['target']])}"
                                                      for n, iv in t["measured"].items()) or "—", _yes_no(t)]
                 for t in doc["targets"]])
    else:
        r.p("No model was evaluated (geometry only), so there are no targets to read.")
    r.h(2, "Root error per set and pipeline")
    r.table(["set", "pipeline", "root error cm", "/ geometry", "/ in-family", "/ twin", "depth bias cm",
             "lateral bias cm", "airborne cm", "grounded cm", "airborne / grounded", "player-frames"],
            [[row["set"] + (" *" if row["out_of_family"] else ""), row["pipeline"], _f(row["root_cm"]),
              _f(row["ratio_geometry"], 2), _f(row["ratio_in_family"], 2),
              _f(row.get("ratio_twin"), 2) + ("" if row.get("twin_paired") in (None, True) else " (unpaired)"),
              _f(row["depth_bias_cm"]),
              _f(row["lateral_bias_cm"]), _f(row["airborne_cm"]), _f(row["grounded_cm"]),
              _f(row["airborne_ratio"], 2), f"{row['player_frames']:,}"] for row in doc["rows"]])
    r.p("`*`: out-of-family. Depth bias: signed error along the line of sight to the true root (+ = too far); "
        "lateral bias: signed error across it, toward the image's right (+). Airborne: lowest true foot joint "
        "above 20 cm; with the simulator's jump rate a set has few such player-frames and those columns are noisy "
        "(the sets with a jump rate of their own have more).")
    if figure:
        r.img(figure, "root error per set, in-family vs out-of-family, 95 % intervals")
    r.h(2, "Paired differences")
    r.p("B − A in cm over the same player-frames (negative = B better); out-of-family − in-family compares two "
        "different sets; held-out families − twin, the same clips (paired where they hold the same player-frames).")
    r.table(["set", "comparison", "B", "A", "B − A cm"],
            [[d["set"], d["kind"], d["b"], d["a"], _f(d["difference_cm"], 2)] for d in doc["differences"]])
    r.h(2, "How this was made")
    prov = doc["provenance"]
    r.code(prov["command"] or "(Python API)")
    for label, m in doc["models"].items():
        t = m.get("training")
        how = (f"trained here: config `{t['config']}` with `{json.dumps(t['overrides'])}` on `{t['data']}`, "
               f"{'reused run' if t['reused'] else 'trained'} `{t['run']}`, best epoch {t.get('best_epoch')}, "
               f"val root error {_n(t.get('val_root_error_cm'))} cm" if t else f"weights `{json.dumps(m['config'])}`")
        r.p(f"Model `{label}`: refiner `{m['refiner']}`, {how}.")
    mach = prov["machine"]
    r.p(f"Code: git commit `{prov['commit'] or 'unknown'}`, fieldsdk {mach['fieldsdk']}, torch {mach['torch']}; "
        f"{mach['cpu']}, {mach['cores']} cores, 1 torch thread. Data under `{prov['data']}`; real data looked for "
        f"in `{doc['real_data']['root']}`. Training {prov['timings']['train_s'] / 60:.1f} min, evaluation "
        f"{prov['timings']['evaluate_s'] / 60:.1f} min; {prov['n_boot']} bootstrap replicates"
        + (" (--quick: tiny data, a few training steps; the numbers only show the command works)."
           if prov["quick"] else "."))
    return r


def _figure(doc: dict[str, Any], out: Path) -> str | None:
    """``figures/cross_family.png``, or None without matplotlib (the ``plot`` extra)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return None
    cats = [n + (" *" if s["out_of_family"] else "") for n, s in doc["sets"].items()]
    series = {p: [next(r["root_cm"] for r in doc["rows"] if r["set"] == n and r["pipeline"] == p)
                  for n in doc["sets"]] for p in dict.fromkeys(r["pipeline"] for r in doc["rows"])}
    series = {p: [{k: (math.nan if v is None else v) for k, v in iv.items()} for iv in ivs]
              for p, ivs in series.items()}
    cross_family_figure(series, cats, [s["out_of_family"] for s in doc["sets"].values()],
                        out / "figures" / "cross_family.png")
    return "figures/cross_family.png"


def write_cross_family_report(res: CrossFamilyResults, out: Path) -> dict[str, Path]:
    """``report.md``, ``report.html``, ``results.json`` and (with matplotlib) ``figures/cross_family.png``."""
    out = Path(out)
    doc = summarize(res)
    fig = _figure(doc, out)
    md, page = render(doc, fig).write(out)
    with atomic_path(out / "results.json") as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1, default=str))
    paths = {"markdown": md, "html": page, "json": out / "results.json"}
    if fig:
        paths["figure"] = out / fig
    return paths
