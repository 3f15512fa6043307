"""Run the kit on one FMU: the model description here, every other check in a process of its own.

An FMU that crashes (a segmentation fault in its library, an abort) takes down only the probe
process of that check; the check is then reported failed with the signal and the last probe the
process announced (:mod:`tdpa.kit.probe`).
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import cases
from .checks import FAIL, PASS, SKIP, Kit, Options, Result
from .interface import covered_groups, model_description, select_configs
from .probe import check_in_probe
from .registry import CHECK_NAMES

__all__ = ["Report", "Prepared", "run_kit", "parse_map", "parse_configs", "parse_assume"]


def parse_map(text: str | None) -> dict:
    """``"v=velocity,f_ve=F_env"`` -> ``{"v": "velocity", "f_ve": "F_env"}`` (kit name = FMU name)."""
    out = {}
    for item in (text or "").replace(";", ",").split(","):
        item = item.strip()
        if not item:
            continue
        kit_name, sep, fmu_name = item.partition("=")
        if not sep or not kit_name.strip() or not fmu_name.strip():
            raise ValueError(f"--map item {item!r}: expected KIT_NAME=FMU_NAME, e.g. v=velocity")
        if kit_name.strip() not in cases.INTERFACE:
            raise ValueError(f"--map item {item!r}: {kit_name.strip()!r} is not a kit name; "
                             f"known: {', '.join(cases.INTERFACE)}")
        out[kit_name.strip()] = fmu_name.strip()
    return out


def parse_assume(text: str | None) -> dict | None:
    """``"reset_enabled=true,pairing=1"`` -> ``{"reset_enabled": True, "pairing": 1}``: parameters
    an FMU does not expose, with the values it has built in (typed as the core's parameters)."""
    import dataclasses

    from tdpa.fmu_src import tdpa_passivity_core as core

    defaults = core.PassivityParams()
    out = {}
    for item in (text or "").replace(";", ",").split(","):
        item = item.strip()
        if not item:
            continue
        name, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not name or not value:
            raise ValueError(f"--assume item {item!r}: expected PARAMETER=VALUE, e.g. reset_enabled=true")
        if name not in cases.PARAMETERS:
            raise ValueError(f"--assume item {item!r}: {name!r} is not a parameter of the core; "
                             f"known: {', '.join(cases.PARAMETERS)}")
        kind = type(getattr(defaults, name))
        try:
            if kind is bool:
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(value)
                out[name] = value.lower() in ("true", "1")
            else:
                out[name] = kind(value)
        except ValueError:
            raise ValueError(f"--assume item {item!r}: {value!r} is not of type {kind.__name__}") from None
    try:
        dataclasses.replace(defaults, **out).validate()
    except core.PassivityParameterError as err:
        raise ValueError(f"--assume: {err}") from None
    return out or None


def parse_configs(text: str | None) -> tuple | None:
    """``"pc,reset,pairing"`` -> the group names; ``None``/``"auto"``: every group the FMU has
    the variables for; ``"auto,time"``: those and the opt-in group ``time``."""
    if text is None or text.strip() in ("", "auto"):
        return None
    groups = tuple(g.strip() for g in text.split(",") if g.strip())
    unknown = [g for g in groups if g not in cases.GROUPS and g != "auto"]
    if unknown:
        raise ValueError(f"--configs: unknown group(s) {', '.join(unknown)}; known: auto, {', '.join(cases.GROUPS)}")
    return groups


@dataclass
class Report:
    fmu: str
    results: list = field(default_factory=list)
    configs: list = field(default_factory=list)  # names of the configurations covered
    duration_s: float = 0.0

    @property
    def passed(self) -> bool:
        return not any(r.status == FAIL for r in self.results)

    def counts(self) -> dict:
        return {s: sum(r.status == s for r in self.results) for s in (PASS, FAIL, SKIP)}

    def result(self, check: str) -> Result:
        return next(r for r in self.results if r.check == check)

    def failed(self) -> list[str]:
        return [r.check for r in self.results if r.status == FAIL]

    def to_dict(self) -> dict:
        return {"fmu": self.fmu, "passed": self.passed, "counts": self.counts(), "configs": self.configs,
                "duration_s": round(self.duration_s, 3), "checks": [r.to_dict() for r in self.results]}


def _facts(fmu_path: str, unzip_dir: str, md, found: dict):
    from .driver import FmuFacts

    cs = md.coSimulation
    return FmuFacts(
        unzip_dir=unzip_dir, guid=md.guid, model_identifier=cs.modelIdentifier,
        names={k: v.name for k, v in found.items()},
        value_references={k: v.valueReference for k, v in found.items()},
        types={k: v.type for k, v in found.items()},
        can_get_set_state=bool(cs.canGetAndSetFMUstate), can_serialize_state=bool(cs.canSerializeFMUstate),
        fixed=tuple(k for k, v in found.items() if v.causality == "parameter" and v.variability == "fixed"),
        outputs=tuple(k for k in cases.OUTPUTS if k in found), fmi_version=md.fmiVersion,
        fixed_step=float(cs.fixedInternalStepSize) if md.fmiVersion == "3.0" and cs.fixedInternalStepSize else None)


class Prepared:
    """One FMU made ready for the checks: its model description judged, its variables found,
    the configurations chosen, the FMU extracted once for all probe processes. ``close()``
    removes the extraction folder."""

    def __init__(self, fmu_path, *, names: dict | None = None, options: Options | None = None,
                 timeout_s: float = 600.0):
        from fmpy import extract, read_model_description

        self.fmu = str(fmu_path)
        self.options = options or Options()
        self.timeout_s = timeout_s
        names = dict(names or {})
        md, found = None, {}
        if not Path(self.fmu).is_file():
            self.md_result = Result("model_description", FAIL, f"no FMU file at {self.fmu}")
        else:
            try:
                md = read_model_description(self.fmu)
            except Exception as err:  # not a zip, no or broken XML: one line, no traceback
                self.md_result = Result("model_description", FAIL,
                                        f"cannot read the model description of {self.fmu}: {err}")
            else:
                self.md_result, found = model_description(self.fmu, names, md)
        asked = self.options.configs
        configs, problems = select_configs(set(found), asked, self.options.assume)
        if md is not None and problems:
            r = self.md_result
            self.md_result = Result("model_description", FAIL, problems[0],
                                    details=problems[1:] + ([r.summary] + r.details if r.status == FAIL else []))
        self.configs = [c.name for c in configs]
        self.groups = covered_groups(set(found), asked, self.options.assume)
        self.usable = md is not None and md.coSimulation is not None and set(cases.REQUIRED) <= set(found)
        self._tmp = None
        if self.usable:
            self._tmp = tempfile.TemporaryDirectory(prefix="tdpa_kit_fmu_")
            extract(self.fmu, unzipdir=self._tmp.name)
            self.facts = _facts(self.fmu, self._tmp.name, md, found)

    def run(self, check: str) -> Result:
        """The result of one check (``model_description`` was judged on construction)."""
        if check not in CHECK_NAMES:
            raise ValueError(f"unknown check {check!r}; known: {', '.join(CHECK_NAMES)}")
        if check == "model_description":
            return self.md_result
        if not self.usable:
            return Result(check, SKIP, "the FMU cannot be driven: see model_description")
        job = {"check": check, "facts": dataclasses.asdict(self.facts), "options": dataclasses.asdict(self.options),
               "configs": self.configs, "groups": sorted(self.groups)}
        return check_in_probe("tdpa.kit.runner:_worker", job, self.timeout_s)

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def run_kit(fmu_path, *, names: dict | None = None, options: Options | None = None, checks=None,
            timeout_s: float = 600.0, progress=None, workers: int | None = None) -> Report:
    """Run the conformance checks on the controller FMU at ``fmu_path``.

    Args:
        names: kit name -> FMU variable name, for an FMU whose names differ (see :func:`parse_map`).
        options: tolerances, configuration groups, sequence lengths (:class:`Options`).
        checks: names of the checks to run (default: all, :data:`CHECK_NAMES`).
        timeout_s: per check, before it is failed as hanging.
        progress: called with each :class:`Result`, in check order.
        workers: probe processes run at a time (default: one per core); each check has its own
            process and instance, so the checks do not interact.

    Returns:
        a :class:`Report`; ``report.passed`` is False when any check failed.
    """
    wanted = CHECK_NAMES if checks is None else tuple(c for c in CHECK_NAMES if c in checks)
    unknown = [c for c in checks or () if c not in CHECK_NAMES]
    if unknown:
        raise ValueError(f"unknown check(s) {', '.join(unknown)}; known: {', '.join(CHECK_NAMES)}")
    t0 = time.perf_counter()
    prepared = Prepared(fmu_path, names=names, options=options, timeout_s=timeout_s)
    report = Report(fmu=prepared.fmu, configs=prepared.configs)
    n = max(1, min(len(wanted), workers or os.cpu_count() or 1))
    try:
        # the threads only wait for the probe processes
        with concurrent.futures.ThreadPoolExecutor(n, thread_name_prefix="tdpa-kit") as pool:
            for result in pool.map(prepared.run, wanted):
                report.results.append(result)
                if progress:
                    progress(result)
    finally:
        prepared.close()
    report.duration_s = time.perf_counter() - t0
    return report


def _worker(job_file: str, result_file: str) -> None:
    from . import registry
    from .driver import FmuFacts

    job = json.loads(Path(job_file).read_text())
    facts = FmuFacts(**{**job["facts"], "fixed": tuple(job["facts"]["fixed"]),
                        "outputs": tuple(job["facts"]["outputs"])})
    opts = job["options"]
    options = Options(**{**opts, "configs": tuple(opts["configs"]) if opts["configs"] is not None else None})
    by_name = {c.name: c for c in cases.CONFIGS}
    kit = Kit(facts, options, [by_name[n] for n in job["configs"]], set(job["groups"]))
    t0 = time.perf_counter()
    result = registry.run_check(job["check"], kit)
    result.duration_s = time.perf_counter() - t0
    tmp = result_file + ".part"
    with open(tmp, "w") as f:
        json.dump(result.to_dict(), f, default=repr)
    os.replace(tmp, result_file)
    sys.stdout.flush()
    sys.stderr.flush()
    # no exit handlers, no library destructors: what an FMU does at process exit is not under test
    os._exit(0)

