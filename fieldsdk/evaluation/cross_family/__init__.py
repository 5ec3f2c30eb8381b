"""The cross-family protocol (issue 11): train on some observation-model families, test on held-out ones, report.

``protocol`` says which families train and which are held out, ``study`` simulates the sets,
trains or takes the refiners and evaluates every pipeline, ``report`` writes what they show::

    from fieldsdk.evaluation.cross_family import (CrossFamilyPlan, parse_model, run_cross_family,
                                                  write_cross_family_report)
    res = run_cross_family(CrossFamilyPlan(out="out/xfam", models=[parse_model("tcn=tcn")], quick=True))
    write_cross_family_report(res, "out/xfam")
"""

from __future__ import annotations

from fieldsdk.evaluation.cross_family.protocol import (EvalSet, Protocol, default_protocol, find_real_data,
                                                       load_protocol)
from fieldsdk.evaluation.cross_family.report import summarize, targets, write_cross_family_report
from fieldsdk.evaluation.cross_family.study import CrossFamilyPlan, CrossFamilyResults, parse_model, run_cross_family

__all__ = ["EvalSet", "Protocol", "default_protocol", "find_real_data", "load_protocol", "CrossFamilyPlan",
           "CrossFamilyResults", "parse_model", "run_cross_family", "summarize", "targets",
           "write_cross_family_report"]
