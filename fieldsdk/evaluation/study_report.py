"""The study's report: the paper's tables with ours beside them, intervals on every difference, figures, provenance."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Any

import torch

from fieldsdk import __version__
from fieldsdk.evaluation.covariates import AIRBORNE_CLEARANCE_M
from fieldsdk.evaluation.evaluator import difference, summarize
from fieldsdk.evaluation.figures import write_breakdowns
from fieldsdk.evaluation.intervals import Interval
from fieldsdk.evaluation.paper import (ABLATIONS, PAPER_DIRECT_ROOT_CM, PAPER_PARAMS_M, PAPER_ROOT_CM,
                                       PAPER_WORLD_MPJPE_CM)
from fieldsdk.evaluation.paper_study import StudyResults
from fieldsdk.evaluation.report import Report
from fieldsdk.io.atomic import atomic_path
from fieldsdk.refiners.nets import build_net, count_parameters

MAIN = ("geometry", "mlp", "tcn", "transformer")
CAPTIONS = {
    "binned_init_error": "root error vs the geometry-initialisation error",
    "binned_foot_clearance": "root error vs lowest-foot clearance",
    "binned_box_height": "root error vs box height",
    "binned_speed": "root error vs player speed",
    "binned_camera_distance": "root error vs distance to the camera",
    "binned_centre_distance": "root error vs distance from the image centre",
    "per_axis": "root error per camera axis",
    "regimes": "gain of the temporal models over the MLP per motion regime",
}


def _f(iv: Interval | None, d: int = 1) -> str:
    return "—" if iv is None or iv.estimate != iv.estimate else iv.format(d)


def _n(x: float | None, d: int = 1, unit: str = "") -> str:
    return "—" if x is None else f"{x:.{d}f}{unit}"


def machine() -> dict[str, Any]:
    """CPU model, core count, torch threads, Python and torch versions."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "python": platform.python_version(), "torch": torch.__version__, "fieldsdk": __version__}


class _Ctx:
    def __init__(self, res: StudyResults) -> None:
        self.res = res
        self.m = res.methods
        self.s = {k: summarize(v, n_boot=res.plan.n_boot) for k, v in res.methods.items()}

    def root(self, key: str) -> Interval | None:
        return self.s[key]["metrics"]["root"] if key in self.s else None

    def metric(self, key: str, name: str) -> Interval | None:
        return self.s[key]["metrics"].get(name) if key in self.s else None

    def diff(self, a: str, b: str, name: str = "root") -> Interval | None:
        if a not in self.m or b not in self.m:
            return None
        return difference(self.m[a], self.m[b], n_boot=self.res.plan.n_boot)[name]


def _main_tables(r: Report, c: _Ctx) -> None:
    r.h(2, "Main results")
    r.p("Root error (cm) end to end through `Pipeline` (ray-ground → refiner → anchored skeleton → world). "
        "**Ours: the study's test data** (see *Data* below); **paper: real FIFA data**. "
        "[low, high] is the 95 % sequence-cluster bootstrap interval.")
    geo = c.root("geometry")
    rows = []
    for k in MAIN:
        if k not in c.s:
            continue
        iv = c.root(k)
        red = "—" if k == "geometry" or geo is None else f"{100 * (1 - iv.estimate / geo.estimate):.1f} %"
        pred = "—" if k == "geometry" else f"{100 * (1 - PAPER_ROOT_CM[k] / PAPER_ROOT_CM['geometry']):.1f} %"
        rows.append([c.m[k].label, _f(iv, 2), _f(c.s[k]["root_median"], 2), _f(c.s[k]["root_p90"], 2),
                     _f(c.metric(k, "world_mpjpe"), 2), _f(c.metric(k, "local_mpjpe"), 2), red,
                     _n(PAPER_ROOT_CM[k]), pred,
                     _n(PAPER_WORLD_MPJPE_CM) if k == "tcn" else "—"])
    r.table(["model", "root error (ours)", "median", "p90", "World MPJPE", "Local MPJPE", "vs geometry",
             "root error (paper)", "vs geometry (paper)", "World MPJPE (paper)"], rows)
    pairs = [("geometry", "mlp"), ("mlp", "tcn"), ("mlp", "transformer"), ("transformer", "tcn")]
    rows = []
    for a, b in pairs:
        if a in c.m and b in c.m:
            pa = PAPER_ROOT_CM[b] - PAPER_ROOT_CM[a]
            rows.append([f"{c.m[b].label} − {c.m[a].label}", _f(c.diff(a, b), 2), _f(c.diff(a, b, "world_mpjpe"), 2),
                         f"{pa:+.1f}"])
    r.p("Paired differences (B − A, the same player-frames; negative = B better):")
    r.table(["difference", "root error (ours)", "World MPJPE (ours)", "root error (paper)"], rows)
    rows = [[c.m[k].label, _f(c.metric(k, "fifa_global"), 4), _f(c.metric(k, "fifa_local"), 4),
             _f(c.metric(k, "fifa_score"), 4), _f(c.metric(k, "depth"), 2), _f(c.metric(k, "depth_bias"), 2),
             _f(c.metric(k, "lateral"), 2), _f(c.metric(k, "reprojection"), 2)] for k in MAIN if k in c.s]
    r.p("FIFA challenge score on its 15 joints (Global MPJPE + 5 × Local MPJPE, metres; the paper does not "
        "report it), and the root error split along the camera ray (depth; bias + = too far) and across it:")
    r.table(["model", "FIFA Global (m)", "FIFA Local (m)", "FIFA score (m)", "depth (cm)", "depth bias (cm)",
             "lateral (cm)", "reprojection (px)"], rows)
    r.p("Coverage: " + "; ".join(f"{c.m[k].label}: {c.s[k]['coverage'].describe()}" for k in MAIN if k in c.s))


def _direct_table(r: Report, c: _Ctx) -> None:
    r.h(2, "Direct vs residual")
    r.p("The same network regressing the absolute camera-space root (direct) instead of a residual on the "
        "ray-ground root; all four trained here with the same budget (see *How this was made*).")
    rows = []
    for arch in ("mlp", "tcn"):
        res, dire = f"{arch}_residual", f"{arch}_direct"
        if res in c.m and dire in c.m:
            rows.append([arch, _f(c.root(res), 2), _f(c.root(dire), 2), _f(c.diff(res, dire), 2),
                         _n(PAPER_ROOT_CM[arch]), _n(PAPER_DIRECT_ROOT_CM[arch], 0)])
    r.table(["network", "residual (ours)", "direct (ours)", "direct − residual (ours)", "residual (paper)",
             "direct (paper)"], rows)


def _ablation_table(r: Report, c: _Ctx) -> None:
    r.h(2, "Input ablation")
    r.p("Each row switches one feature group off (`fieldsdk/refiners/features.py`) and is trained with the "
        "same (ablation) budget as its all-inputs row. The paper's ablation numbers are not reproduced here "
        "(we did not have them in machine-readable form): only ours, with intervals on every difference "
        "to the full model. The Transformer has no joint-mask input (it masks attention instead), so it has "
        "no such row.")
    for arch in ("tcn", "transformer"):
        full = f"{arch}_all_inputs"
        if full not in c.m:
            continue
        rows = [[f"{arch}, all inputs", _f(c.root(full), 2), "—", _f(c.metric(full, "world_mpjpe"), 2)]]
        for name, groups in ABLATIONS.items():
            k = f"{arch}_no_{'_'.join(groups)}"
            if k in c.m:
                rows.append([f"without {name}", _f(c.root(k), 2), _f(c.diff(full, k), 2),
                             _f(c.metric(k, "world_mpjpe"), 2)])
        r.table([arch, "root error (cm)", "− all inputs (cm)", "World MPJPE (cm)"], rows)


def _temporal_table(r: Report, c: _Ctx) -> None:
    r.h(2, "Temporal consistency")
    r.p("Root velocity error (cm/s) and acceleration error (m/s²) over consecutive valid frames of a track "
        "(50 fps differences; the frame-wise noise of a geometric root is amplified by 50 and 2,500).")
    rows = []
    for k in MAIN:
        if k in c.s:
            rows.append([c.m[k].label, _f(c.metric(k, "velocity"), 1), _f(c.metric(k, "acceleration"), 1),
                         _f(c.diff("mlp", k, "velocity"), 1) if k not in ("mlp", "geometry") else "—",
                         _f(c.diff("mlp", k, "acceleration"), 1) if k not in ("mlp", "geometry") else "—"])
    r.table(["model", "velocity error", "acceleration error", "velocity − mlp", "acceleration − mlp"], rows)


def _arch_table(r: Report, c: _Ctx) -> None:
    r.h(2, "Architecture and parameters")
    rows = []
    for arch, inputs in (("mlp", 370), ("tcn", 370), ("transformer", 345)):
        n = count_parameters(build_net(arch, in_features=inputs))
        t = c.res.training.get(arch, {})
        src = "shipped weights" if t.get("shipped") else "trained here"
        rows.append([arch, f"{n:,}", f"{PAPER_PARAMS_M[arch]:.3f} M", str(inputs), src,
                     f"{t.get('steps') or 0:,} × {t.get('batch_size') or '—'}", _n(t.get("val_root_error_cm"), 2)])
    r.table(["network", "parameters (ours)", "parameters (paper)", "inputs", "main-row weights",
             "steps to the selected epoch × windows", "val root error (cm, its own val split)"], rows)
    rows = [[k, str(v.get("steps") or 0), _n(v.get("train_s"), 0, " s"), _n(v.get("val_root_error_cm"), 2),
             "reused" if v.get("reused") else "trained"]
            for k, v in c.res.training.items() if k in c.res.configs]
    if rows:
        r.p("Trained configurations (run directories under the study's `--runs`):")
        r.table(["configuration", "steps", "training time", "val root error (cm)", ""], rows)


def _figures(r: Report, c: _Ctx, out: Path) -> None:
    keys = [k for k in MAIN if k in c.m]
    temporal = [c.m[k].label for k in ("tcn", "transformer") if k in c.m]
    paths = write_breakdowns([c.m[k] for k in keys], out / "figures",
                             reference=c.m["mlp"].label if "mlp" in c.m else None, temporal=temporal,
                             title_note=" (simulator data)" if c.res.data.get("simulated") else "")
    r.h(2, "Breakdowns")
    r.p("Root error per quantile bin of each covariate (bins from the geometry row's player-frames), with 95 % "
        "bands; data in `figures/breakdowns.json`. Motion regimes: airborne when the lowest foot is over "
        f"{AIRBORNE_CLEARANCE_M:.2f} m, else standing < 0.5 m/s ≤ walking < 2 m/s ≤ running (true horizontal root speed).")
    for name, p in paths.items():
        if p.suffix == ".png":
            r.img(f"figures/{p.name}", CAPTIONS.get(name, name))


def _provenance(r: Report, c: _Ctx) -> None:
    res, plan = c.res, c.res.plan
    d = res.data
    r.h(2, "How this was made")
    r.code(plan.command or "(Python API)")
    mach = machine()
    sim = "simulated (fieldsdk synth)" if d.get("simulated") else "not marked as simulated"
    r.p(f"Code: git commit `{plan.commit or 'unknown'}`, fieldsdk {mach['fieldsdk']}, "
        f"torch {mach['torch']}, Python {mach['python']}. Machine: {mach['cpu']}, {mach['cores']} cores, "
        f"1 torch thread. Training {res.timings['train_s'] / 60:.1f} min, evaluation "
        f"{res.timings['evaluate_s'] / 60:.1f} min.")
    r.p(f"Data: `{d['root']}`, {sim}; seed {d.get('seed', '—')}, {d.get('n_sequences', '—')} clips × "
        f"{d.get('frames', '—')} frames, splits {json.dumps(d.get('splits', {}))}; evaluated on "
        f"{len(d['test_sequences'])} {plan.split} clips ({d['test_frames']:,} frames). Training budget of the "
        f"residual/direct rows: `{json.dumps(plan.budget)}`; the ablation rows and their all-inputs rows add "
        f"`{json.dumps(plan.ablation_budget)}`; main rows: "
        f"{'the shipped weights' if plan.main_weights == 'shipped' else 'the trained residual rows'}.")


def default_notes(c: _Ctx) -> list[str]:
    """The caveats that follow from the plan and the numbers themselves."""
    res, plan = c.res, c.res.plan
    d = res.data
    out = []
    geo = c.root("geometry")
    if d.get("simulated"):
        out.append(f"**Simulator data, not real footage.** Our clips come from `fieldsdk synth` (seed "
                   f"{d.get('seed')}); the geometry error there ({_f(geo, 1)} cm) is set by the simulator's upstream "
                   f"noise model, not by real detectors (paper: {PAPER_ROOT_CM['geometry']} cm on real data). "
                   "Compare proportions and orderings, not centimetres.")
    if plan.main_weights == "shipped":
        out.append("**Main rows use the shipped weights**, trained by `fieldsdk train` on a *different* simulated "
                   "data set (120 clips, seed 0, docs/refiners.md) with budgets that fit two CPU cores (12,000 to "
                   "24,000 steps), far less than the paper's training; this study's data use another seed, so no "
                   "clip or camera rig of the test split was seen in training.")
    def steps(b):
        return (b.get("optim.steps_per_epoch") or 0) * (b.get("optim.epochs") or 0)
    abl = {**plan.budget, **plan.ablation_budget}
    out.append(f"**Short training for the trained rows**: {steps(plan.budget)} steps of 64 windows for residual vs "
               f"direct, {steps(abl)} for the ablation rows (the paper trains up to 60 full epochs), because "
               f"{len(res.configs)} trainings had to share two CPU cores with other work within about an hour. "
               "Their differences "
               "describe early training; a feature group that helps late may not show yet, and direct regression, "
               "which starts from nothing, is hit hardest.")
    order = [k for k in ("mlp", "tcn", "transformer") if k in c.s]
    if len(order) == 3:
        ours = sorted(order, key=lambda k: c.root(k).estimate)
        paper = sorted(order, key=lambda k: PAPER_ROOT_CM[k])
        same = "the same as" if ours == paper else "different from"
        out.append(f"Ordering of the refiners by root error: ours {' < '.join(ours)}, {same} the paper's "
                   f"({' < '.join(paper)}).")
    n = len(d.get("test_sequences", []))
    out.append(f"**{n} test clips**: the intervals resample whole clips, so with few clips they are rough "
               "(and they cover clip-to-clip variation of this simulator only).")
    return out


def write_study_report(res: StudyResults, out: Path, notes: list[str] | None = None) -> dict[str, Path]:
    """``report.md``, ``report.html`` (self-contained), ``figures/*.png`` and ``results.json`` under ``out``."""
    out = Path(out)
    c = _Ctx(res)
    sim = " (simulator data)" if res.data.get("simulated") else ""
    r = Report(f"fieldsdk study: the paper's configurations{sim}")
    r.p("Every table of the paper's evaluation with ours beside it. **Ours are measured on the data named "
        "under *How this was made*" + (", which is simulated, not real footage" if sim else "") +
        "; the paper's are on real FIFA broadcasts.** Differences carry 95 % intervals from a paired "
        "bootstrap over sequences.")
    r.h(2, "Where ours differ from the paper, and why")
    for n in default_notes(c) + list(notes or []):
        r.p(n)
    _main_tables(r, c)
    _direct_table(r, c)
    _ablation_table(r, c)
    _temporal_table(r, c)
    _arch_table(r, c)
    _figures(r, c, out)
    _provenance(r, c)
    md, page = r.write(out)
    doc = {"plan": {k: str(v) if isinstance(v, Path) else v for k, v in vars(res.plan).items()},
           "data": res.data, "training": res.training, "timings": res.timings, "machine": machine(),
           "rows": {k: {"label": c.m[k].label, "metrics": {n: iv.as_dict() for n, iv in s["metrics"].items()},
                        "root_median": s["root_median"].as_dict(), "root_p90": s["root_p90"].as_dict(),
                        "coverage": s["coverage"].as_dict()} for k, s in c.s.items()}}
    with atomic_path(out / "results.json") as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1, default=str).replace("NaN", "null"))
    return {"markdown": md, "html": page, "json": out / "results.json"}
