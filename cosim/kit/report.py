"""The kit's report as text (one line per check, the first failing sample, a summary) or JSON."""
from __future__ import annotations

import json
import math

from .registry import DESCRIPTIONS

__all__ = ["format_result", "format_report", "report_json"]

_MARK = {"pass": "PASS", "fail": "FAIL", "skip": "SKIP"}


def _values(d) -> str:
    if not isinstance(d, dict):
        return str(d)
    return ", ".join(f"{k} = {v!r}" for k, v in d.items())


def format_result(r, *, verbose: bool = False) -> list[str]:
    """Lines for one check: ``PASS  name  summary``, and for a failure its first failing sample."""
    lines = [f"{_MARK[r.status]}  {r.check:<17} {r.summary}"]
    m = r.mismatch or {}
    if r.status == "fail" and m:
        pad = " " * 6
        for key, label in (("config", "configuration"), ("sequence", "sequence"), ("sample", "sample")):
            if key in m:
                lines.append(f"{pad}{label + ':':<15}{m[key]}")
        for key, label in (("inputs", "inputs"), ("expected", "expected"), ("actual", "actual")):
            if key in m:
                lines.append(f"{pad}{label + ':':<15}{_values(m[key])}")
        if "differs" in m:
            lines.append(f"{pad}{'differs:':<15}{', '.join(m['differs'])}")
        for key in ("problems", "accepted"):
            for item in m.get(key, [])[1:]:
                lines.append(f"{pad}also: {item}")
    if r.status == "fail" or verbose:
        lines += [f"      {d}" for d in r.details]
    return lines


def format_report(report, *, verbose: bool = False) -> str:
    lines = [f"tdpa check {report.fmu}"]
    for r in report.results:
        lines += format_result(r, verbose=verbose)
    c = report.counts()
    lines.append(f"{'passed' if report.passed else 'FAILED'}: {c['pass']} passed, {c['fail']} failed, "
                 f"{c['skip']} skipped ({len(report.results)} checks) in {report.duration_s:.1f} s")
    return "\n".join(lines)


def _strict(x):
    """Standard JSON has no NaN or infinity: such floats (a bad input the kit sent) become text."""
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_strict(v) for v in x]
    return x


def report_json(report) -> str:
    """The report as standard JSON: fmu, passed, counts, configs, duration_s, checks (check,
    status, summary, details, mismatch, duration_s) and the checks' descriptions."""
    d = report.to_dict()
    d["descriptions"] = {k: DESCRIPTIONS[k] for k in (r["check"] for r in d["checks"])}
    return json.dumps(_strict(d), indent=2, default=repr, allow_nan=False)
