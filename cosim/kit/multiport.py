"""The kit's checks of M-port (multi-axis) passivity-controller FMUs.

An M-port controller has, per axis ``a``, the inputs ``v_<a>``, ``f_ve_<a>`` (and optionally
``f_hc_<a>``, ``f_reset_noise_<a>``), the output ``f_out_<a>`` (optionally ``f_pc_<a>``,
``alpha_<a>``, ``E_obs_<a>``), the output ``E_obs`` and optionally ``E_pc``, ``E_undelivered``,
``reset_count``, ``reset_active`` and the parameters of :data:`tdpa_multiaxis_core.PARAMETER_SPECS`.
The checks:

- ``mport_model_description``: the required variables exist with the right causality and type;
- ``mport_numbers``: outputs equal the M-port core (:mod:`tdpa_multiaxis_core`) sample by sample,
  in every configuration the FMU has parameters for (summed and per-axis PO, reset, held pairing,
  clipping), on random 3-axis sequences and a closed-loop recording of a corner hit;
- ``mport_passivity``: with the PC on and no clipping, the energy that entered the ports,
  ``sum_k sum_a f_out_a(k) v_a(k) dT``, computed by the kit from the port signals alone, is
  ``>= -tol`` at every sample where the device moves (per-axis PO: on every axis as well), on
  sequences whose environment generates energy on every axis: a PO that leaves out an axis lets
  that axis's generated energy through;
- ``mport_bad_input``: NaN, inf and overflowing values on each input of each axis are refused
  with a non-OK status and a message naming the variable, and a good retry continues exactly like
  the undisturbed run.

Each check runs in a probe process of its own (:mod:`tdpa.kit.probe`), so an FMU that crashes
fails that check only. The report is :class:`tdpa.kit.runner.Report`.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import sys
import tempfile
import time
from pathlib import Path

from fmpy.fmi2 import fmi2OK
from tdpa.fmu_src import tdpa_multiaxis_core as ma
from tdpa.fmu_src import tdpa_passivity_core as one_port

from .checks import FAIL, PASS, SKIP, Result
from .driver import FmuFacts, Instance, status_name
from .probe import check_in_probe
from .runner import Report


class CheckFailed(Exception):
    """Ends a check with a failure (``summary``, ``mismatch``: the first failing sample)."""

    def __init__(self, summary: str, mismatch: dict | None = None):
        super().__init__(summary)
        self.summary = summary
        self.mismatch = mismatch

__all__ = ["MPORT_CHECKS", "AXES", "run_multiport_kit"]

AXES = ("x", "y", "z")
AXIS_INPUTS = ("v", "f_ve", "f_hc", "f_reset_noise")
AXIS_OUTPUTS = ("f_out", "f_pc", "alpha", "E_obs")
OUTPUTS = ("E_obs", "E_pc", "E_undelivered", "reset_count", "reset_active")
PARAMETERS = tuple(s.name for s in ma.PARAMETER_SPECS)
MPORT_CHECKS = {
    "mport_model_description": "per-axis inputs v_*, f_ve_*, outputs f_out_* and E_obs exist with causality and type",
    "mport_numbers": "outputs equal the M-port core sample by sample in every configuration the FMU has",
    "mport_passivity": "the kit's own sum over the ports of f_out v dT stays >= -tol (PC on, no clipping)",
    "mport_bad_input": "bad values on each input of each axis are refused, named, and a retry is undisturbed",
}
DT = 1e-3
# configuration name -> core parameters over the defaults; those whose parameters the FMU lacks are skipped
CONFIGS = {
    "summed": {}, "summed-reset": {"reset_enabled": True}, "summed-held": {"pairing": one_port.PAIRING_HELD},
    "summed-clip": {"f_max": 20.0, "reset_enabled": True},
    "per-axis": {"po_mode": ma.PO_PER_AXIS}, "per-axis-reset": {"po_mode": ma.PO_PER_AXIS, "reset_enabled": True},
}
PASSIVE_CONFIGS = ("summed", "per-axis")


def _names(axes) -> tuple[tuple, tuple, tuple]:
    inputs = tuple(f"{n}_{a}" for n in AXIS_INPUTS for a in axes)
    outputs = tuple(f"{n}_{a}" for n in AXIS_OUTPUTS for a in axes) + OUTPUTS
    required = tuple(f"{n}_{a}" for n in ("v", "f_ve", "f_out") for a in axes) + ("E_obs",)
    return inputs, outputs, required


def model_description(md, axes) -> tuple[Result, dict]:
    """Judge the variables; returns the result and ``{name: variable}`` of those the kit uses."""
    inputs, outputs, required = _names(axes)
    found, problems = {}, []
    by_name = {v.name: v for v in md.modelVariables}
    for name in inputs + outputs + PARAMETERS:
        v = by_name.get(name)
        if v is None:
            if name in required:
                problems.append(f"{name}: missing")
            continue
        causality = "input" if name in inputs else ("output" if name in outputs else "parameter")
        spec = next((s for s in ma.PARAMETER_SPECS if s.name == name), None)
        kind = spec.kind if spec else ("Integer" if name == "reset_count" else
                                       "Boolean" if name == "reset_active" else "Real")
        if v.causality != causality or v.type != kind:
            problems.append(f"{name}: {v.causality} {v.type}, expected {causality} {kind}")
            continue
        found[name] = v
    if md.coSimulation is None:
        problems.insert(0, "no co-simulation interface")
    if problems:
        return Result("mport_model_description", FAIL, problems[0], details=problems[1:]), found
    return Result("mport_model_description", PASS, f"{len(found)} variables over {len(axes)} axes "
                  f"({sum(n in found for n in PARAMETERS)} parameters)"), found


# ---------------------------------------------------------------------------------------------
# sequences: each sample is {input name: value}

def random_sequence(seed: int, n: int, axes, *, generating: bool = False) -> list[dict]:
    """Random samples; every 40 samples, 15 quiet ones (forces 0, so the reset rule fires).
    ``generating``: the environment pushes along the motion on every axis (``f_ve v < 0``: it
    generates energy the PC has to dissipate), with the device never at rest."""
    rng = random.Random(seed)
    out = []
    for k in range(n):
        quiet = k % 40 >= 25 and not generating
        s = {}
        for a in axes:
            v = rng.uniform(0.02, 0.3) * rng.choice((-1.0, 1.0))
            if not generating and rng.random() < 0.05:
                v = 0.0
            f = -math.copysign(rng.uniform(0.0, 40.0), v) if generating else rng.uniform(-10.0, 40.0)
            s[f"v_{a}"], s[f"f_ve_{a}"] = v, 0.0 if quiet else f
            s[f"f_hc_{a}"] = 0.0 if quiet else -math.copysign(1.0, v) * (v != 0.0)
            s[f"f_reset_noise_{a}"] = 0.0
        out.append(s)
    return out


def recorded_sequence(axes, stop_time: float = 0.3) -> list[dict]:
    """The plant's signals of the 3-axis loop's corner hit (summed PO, reset on), on the cores:
    the approach, the hit and the first bounces."""
    from tdpa import multiaxis

    r = multiaxis.run_reference(multiaxis.get_scenario("corner/summed-reset").start_values, stop_time=stop_time)
    return [{f"{n}_{a}": float(r[f"plant.{n}_{a}"][k]) for n in AXIS_INPUTS for a in axes}
            for k in range(1, len(r))]


def core_run(params: ma.MultiAxisParams, samples, axes) -> list:
    """The core's outputs (as FMU names) per sample, or the exception that refuses it."""
    state = ma.initial_state(params, len(axes))
    outs = []
    for s in samples:
        try:
            state, o = ma.multiaxis_step(params, state, dt=DT, **{n: [s[f"{n}_{a}"] for a in axes]
                                                                  for n in AXIS_INPUTS})
        except ma.PassivityInputError as err:
            outs.append(err)
            continue
        outs.append(o.as_fmu_outputs(axes))
    return outs


class _Kit:
    def __init__(self, facts: FmuFacts, axes, samples: int = 300):
        self.facts, self.axes, self.has = facts, tuple(axes), set(facts.names)
        self.samples = samples  # per random sequence; the recording is as many ms
        self.count = 0

    def configs(self) -> dict:
        return {name: vals for name, vals in CONFIGS.items() if all(k in self.has for k in vals)}

    def start(self, values: dict) -> Instance:
        self.count += 1
        inst = Instance(self.facts, f"mport{self.count}")
        params = ma.MultiAxisParams(**values)
        status, stage = inst.initialize({n: getattr(params, n) for n in PARAMETERS if n in self.has})
        if status != fmi2OK:
            raise CheckFailed(f"{stage} gave {status_name(status)} for valid parameters {values}: {inst.last_error()}")
        return inst

    def run(self, inst: Instance, samples) -> list:
        outs = []
        for s in samples:
            status = inst.step({k: v for k, v in s.items() if k in self.has}, DT)
            outs.append(inst.outputs() if status == fmi2OK else status)
        return outs

    def adapt(self, samples) -> list[dict]:
        """An input the FMU lacks is 0 for the core too."""
        return [{k: (v if k in self.has else 0.0) for k, v in s.items()} for s in samples]


def _compare(expected, actual, *, what: str, inst: Instance) -> None:
    for n, (e, a) in enumerate(zip(expected, actual, strict=True)):
        if isinstance(e, Exception):
            if isinstance(a, int):
                continue
            raise CheckFailed(f"{what}, sample {n}: the core refuses it ({e}) but the FMU accepted it")
        if isinstance(a, int):
            raise CheckFailed(f"{what}, sample {n}: fmi2DoStep gave {status_name(a)}: {inst.last_error()}")
        differs = [k for k in a if e[k] != a[k]]
        if differs:
            shown = ", ".join(f"{k} = {a[k]!r}, core {e[k]!r}" for k in differs[:3])
            raise CheckFailed(f"{what}, sample {n}: {shown}",
                              {"sequence": what, "sample": n, "differs": differs,
                               "expected": {k: e[k] for k in differs}, "actual": {k: a[k] for k in differs}})


def numbers(kit: _Kit) -> Result:
    total = 0
    configs = kit.configs()
    recording = recorded_sequence(kit.axes, kit.samples * DT)
    for i, (name, values) in enumerate(configs.items()):
        params = ma.MultiAxisParams(**values).validate()
        for label, seq in ((f"random {i}", random_sequence(100 + i, kit.samples, kit.axes)),
                           ("corner hit recording", recording)):
            samples = kit.adapt(seq)
            inst = kit.start(values)
            initial = ma.initial_outputs(ma.initial_state(params, len(kit.axes))).as_fmu_outputs(kit.axes)
            got = inst.outputs()
            if any(initial[k] != got[k] for k in got):
                raise CheckFailed(f"{name}: outputs after initialisation differ from the core's: {got}")
            _compare(core_run(params, samples, kit.axes), kit.run(inst, samples), what=f"{name} on {label}",
                     inst=inst)
            inst.free()
            total += len(samples)
    return Result("mport_numbers", PASS, f"{len(configs)} configurations x 2 sequences, {total} samples equal to "
                  f"the core (==)", details=["configurations: " + ", ".join(configs)])


def passivity(kit: _Kit, tol_J: float = 1e-12) -> Result:
    configs = [c for c in PASSIVE_CONFIGS if c in kit.configs()]
    judged = 0
    for i, name in enumerate(configs):
        values = {**CONFIGS[name], **({"f_max": 1e6} if "f_max" in kit.has else {})}
        samples = kit.adapt(random_sequence(500 + i, kit.samples, kit.axes, generating=True))
        inst = kit.start(values)
        outs = kit.run(inst, samples)
        energy = {a: 0.0 for a in kit.axes}
        scale = 0.0
        for n, (s, o) in enumerate(zip(samples, outs, strict=True)):
            if isinstance(o, int):
                raise CheckFailed(f"{name}, sample {n}: fmi2DoStep gave {status_name(o)}: {inst.last_error()}")
            for a in kit.axes:
                term = o[f"f_out_{a}"] * s[f"v_{a}"] * DT
                energy[a] += term
                scale += abs(term)
            tol = tol_J + 1e-9 * scale
            ports = [("the sum of the ports", math.fsum(energy.values()))]
            if name.startswith("per-axis"):
                ports += [(f"axis {a}", energy[a]) for a in kit.axes]
            for what, e in ports:
                if e < -tol:
                    raise CheckFailed(f"{name}, sample {n}: energy into {what} sum_k f_out v dT = {e!r} J "
                                      f"< -{tol:.3g} J",
                                      {"sequence": f"{name}, environment generating on every axis", "sample": n,
                                       "expected": f">= -{tol:.3g} J", "actual": {k: energy[k] for k in kit.axes}})
            judged += 1
        inst.free()
    if not configs:
        return Result("mport_passivity", SKIP, "no configuration with the PC on and no reset")
    return Result("mport_passivity", PASS, f"{judged} samples in {len(configs)} configurations ({', '.join(configs)}): "
                  f"the ports' energy from their own signals >= -({tol_J:g} J + 1e-9 of the terms)")


def bad_input(kit: _Kit) -> Result:
    values = {"reset_enabled": True} if "reset_enabled" in kit.has else {}
    samples = kit.adapt(random_sequence(41, 40, kit.axes))
    head, tail = samples[:25], samples[25:]
    inst = kit.start(values)
    undisturbed = kit.run(inst, samples)
    inst.free()
    if any(isinstance(o, int) for o in undisturbed):
        raise CheckFailed("the undisturbed run was refused")
    tried = []
    # every input of every axis gets a bad value, the kinds (NaN, -inf, beyond the input limit)
    # taking turns, so each axis sees each kind
    kinds = (math.nan, -math.inf, 2.0 * one_port.INPUT_LIMIT)
    names = [f"{n}_{a}" for n in AXIS_INPUTS for a in kit.axes if f"{n}_{a}" in kit.has]
    probes = [(name, kinds[(j + j // len(kit.axes)) % len(kinds)]) for j, name in enumerate(names)]
    for name, bad in probes:
        inst = kit.start(values)
        kit.run(inst, head)
        status = inst.step({k: v for k, v in {**tail[0], name: bad}.items() if k in kit.has}, DT)
        if status == fmi2OK:
            raise CheckFailed(f"{name} = {bad!r} at sample 25 was accepted (fmi2OK)",
                           {"sample": 25, "inputs": {name: bad}, "expected": "a non-OK status", "actual": "fmi2OK"})
        message = inst.last_error()
        if name not in message:
            raise CheckFailed(f"{name} = {bad!r} was refused, but the message does not name {name}: {message!r}")
        _compare(undisturbed[25:], kit.run(inst, tail), what=f"retried after {name} = {bad!r}", inst=inst)
        tried.append(f"{name} = {bad!r}: {status_name(status)}")
        inst.free()
    return Result("mport_bad_input", PASS, f"{len(tried)} bad inputs over {len(kit.axes)} axes refused and named, "
                  f"each good retry continued exactly like the undisturbed run", details=tried)


_RUNS = {"mport_numbers": numbers, "mport_passivity": passivity, "mport_bad_input": bad_input}


def _facts(unzip_dir: str, md, found: dict, outputs: tuple) -> FmuFacts:
    """What the driver needs of the FMU; the kit's names are the FMU's own."""
    cs = md.coSimulation
    return FmuFacts(
        unzip_dir=unzip_dir, guid=md.guid, model_identifier=cs.modelIdentifier,
        names={k: v.name for k, v in found.items()}, value_references={k: v.valueReference for k, v in found.items()},
        types={k: v.type for k, v in found.items()},
        can_get_set_state=bool(cs.canGetAndSetFMUstate), can_serialize_state=bool(cs.canSerializeFMUstate),
        fixed=tuple(k for k, v in found.items() if v.causality == "parameter" and v.variability == "fixed"),
        outputs=outputs)


def run_multiport_kit(fmu_path, *, axes=AXES, checks=None, samples: int = 300, timeout_s: float = 600.0) -> Report:
    """Run the M-port checks (all, or ``checks``) on the controller FMU at ``fmu_path``, with
    ``samples`` samples per random sequence (and as many ms of the closed-loop recording)."""
    from fmpy import extract, read_model_description

    checks = tuple(MPORT_CHECKS) if checks is None else tuple(checks)
    unknown = [c for c in checks if c not in MPORT_CHECKS]
    if unknown:
        raise ValueError(f"unknown check {unknown[0]!r}; known: {', '.join(MPORT_CHECKS)}")
    t0 = time.perf_counter()
    report = Report(str(fmu_path), configs=list(CONFIGS))
    md = read_model_description(str(fmu_path))
    md_result, found = model_description(md, axes)
    if "mport_model_description" in checks:
        report.results.append(md_result)
    with tempfile.TemporaryDirectory(prefix="tdpa_mport_fmu_") as tmp:
        extract(str(fmu_path), unzipdir=tmp)
        facts = _facts(tmp, md, found, tuple(n for n in _names(axes)[1] if n in found))
        for check in checks:
            if check == "mport_model_description":
                continue
            if md_result.status == FAIL:
                report.results.append(Result(check, SKIP, "the FMU cannot be driven: see mport_model_description"))
            else:
                job = {"check": check, "facts": dataclasses.asdict(facts), "axes": list(axes), "samples": samples}
                report.results.append(check_in_probe("tdpa.kit.multiport:_worker", job, timeout_s))
    report.configs = list(_Kit(facts, axes).configs())
    report.duration_s = time.perf_counter() - t0
    return report


def _worker(job_file: str, result_file: str) -> None:
    job = json.loads(Path(job_file).read_text())
    facts = FmuFacts(**{**job["facts"], "fixed": tuple(job["facts"]["fixed"]),
                        "outputs": tuple(job["facts"]["outputs"])})
    kit = _Kit(facts, job["axes"], job["samples"])
    t0 = time.perf_counter()
    try:
        result = _RUNS[job["check"]](kit)
    except CheckFailed as err:
        result = Result(job["check"], FAIL, err.summary, mismatch=err.mismatch)
    result.duration_s = time.perf_counter() - t0
    with open(result_file + ".part", "w") as f:
        json.dump(result.to_dict(), f, default=repr)
    os.replace(result_file + ".part", result_file)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # what an FMU does at process exit is not under test

