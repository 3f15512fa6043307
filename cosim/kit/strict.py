"""The kit's checks of what a strict importer (Dymola, Simulink's FMU block, OMSimulator) relies
on, each a function ``check(kit) -> Result`` as in :mod:`tdpa.kit.checks`:

- ``structure``: every output declares its ``dependencies``, and what the FMU does agrees with
  them: setting an input without a step changes only the outputs that declare a dependency on
  it; in Initialization Mode, moving a parameter changes only outputs declared
  ``initial="calculated"`` and listed in ``InitialUnknowns`` with that parameter;
- ``status_codes``: the FMI 2.0 status of each refusal is the one the standard means:
  ``fmi2Error`` for a call out of sequence, a fixed parameter set after initialisation, an
  invalid parameter at ``fmi2ExitInitializationMode`` (then recoverable: a valid value is
  accepted), a corrupt serialised FMU state (single-bit flips at spread positions); another
  FMU's GUID is refused at ``fmi2Instantiate``; no message has a NULL category;
- ``logging_off``: with ``loggingOn = fmi2False`` the reason of a refusal still reaches the host;
- ``numbers_parse``: every numeric attribute of the model description reads back in C as it is
  written (no subnormal, no overflow; :func:`tdpa.build.model_structure.unparsable_numbers`).
"""
from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

from fmpy.fmi2 import fmi2Error, fmi2OK
from tdpa.fmu_src import tdpa_passivity_core as core

from . import cases
from .checks import PASS, SKIP, Kit, Result, probe
from .checks import CheckFailure as Failure
from .driver import call, instantiate_logged, status_name

__all__ = ["DESCRIPTIONS", "CHECKS"]

DESCRIPTIONS = {
    "structure": "outputs declare dependencies, and setting an input or (in initialisation) a parameter "
                 "changes only the outputs that declare it",
    "status_codes": "refusals return fmi2Error as FMI 2.0 means it; a wrong GUID and corrupt states are "
                    "refused; every message has a category",
    "logging_off": "with loggingOn = fmi2False the reason of a refusal still reaches the host",
    "numbers_parse": "every numeric attribute of the model description reads back in C (no subnormal, no overflow)",
}

# an invalid value of each parameter the kit knows, tried in this order (the core decides)
_INVALID = (("eps", -1.0), ("tau", -0.001), ("f_max", 0.0), ("v_min", -1.0), ("a_max", -1.0), ("pairing", 7),
            ("reset_mode", 2))
# bits flipped in a serialised state: every bit of the first bytes, then one bit at this many spread positions
_HEADER_BYTES = 24
_SPREAD_FLIPS = 120


def _xml_root(kit: Kit) -> ET.Element:
    return ET.parse(Path(kit.facts.unzip_dir) / "modelDescription.xml").getroot()


def _declared(kit: Kit):
    """``(initial, deps, initial_deps)`` by FMU variable name: each output's ``initial``, its
    Outputs ``dependencies`` (None: attribute absent) and its InitialUnknowns dependencies
    (absent: not listed), all as sets of variable names."""
    root = _xml_root(kit)
    fmi3 = root.get("fmiVersion") == "3.0"  # variables by value reference, ModelStructure/Output
    variables = list(root.find("ModelVariables")) if fmi3 else list(root.iter("ScalarVariable"))
    name_of = {sv.get("valueReference") if fmi3 else str(i): sv.get("name") for i, sv in enumerate(variables, start=1)}
    initial = {sv.get("name"): sv.get("initial") or "exact" for sv in variables if sv.get("causality") == "output"}

    def listed(section):
        out = {}
        path, key = (f"ModelStructure/{section[:-1]}", "valueReference") if fmi3 else \
            (f"ModelStructure/{section}/Unknown", "index")
        for u in root.findall(path):
            text = u.get("dependencies")
            out[name_of.get(u.get(key))] = None if text is None else {name_of.get(i) for i in text.split()}
        return out

    return initial, listed("Outputs"), listed("InitialUnknowns")


def _other_value(value):
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    return value * 2.0 + 1.0


def _valid_moves(kit: Kit) -> list[tuple[str, object]]:
    """``(parameter, value)``: each parameter the FMU has moved off the core's default, where
    the core accepts the value."""
    base = core.PassivityParams()
    moves = []
    for name in cases.PARAMETERS:
        if name not in kit.has:
            continue
        value = _other_value(getattr(base, name))
        try:
            dataclasses.replace(base, **{name: value}).validate()
        except core.PassivityParameterError:
            value = getattr(base, name) - 1 if isinstance(value, int) and not isinstance(value, bool) else None
            if value is None:
                continue
            try:
                dataclasses.replace(base, **{name: value}).validate()
            except core.PassivityParameterError:
                continue
        moves.append((name, value))
    return moves


def structure(kit: Kit) -> Result:
    initial, deps, initial_deps = _declared(kit)
    fmu = kit.facts.names
    outputs = list(kit.facts.outputs)
    missing = [fmu[n] for n in outputs if deps.get(fmu[n], None) is None]
    if missing:
        raise Failure(f"output {missing[0]} declares no dependencies: an importer must assume it depends on every "
                       f"input (a false algebraic loop)", {"without_dependencies": missing})
    facts = []
    # after initialisation and some steps: set each input without a step
    cfg = next(c for c in kit.configs if c.name == "defaults")
    samples = kit.adapt(cases.random_sequence(71, 30, eps=cfg.params().eps, with_hc="f_hc" in kit.has).samples)
    probe("structure: inputs set without a step")
    inst = kit.start(cfg, "structure")
    outs = kit.run(inst, samples)
    if any(isinstance(o, int) for o in outs):
        raise Failure(f"fmi2DoStep refused a valid sample: {inst.last_error() or 'no message'}")
    before = inst.outputs()
    inputs = [n for n in cases.INPUTS if n in kit.has]
    for name in inputs:
        current = kit.inputs(samples[-1])[name]
        status = inst.set({name: current * 3.0 + 7.5})
        if status != fmi2OK:
            raise Failure(f"fmi2Set of input {name} gave {status_name(status)}: {inst.last_error() or 'no message'}")
        after = inst.outputs()
        for out in outputs:
            if not kit.equal(before[out], after[out]) and fmu[name] not in deps[fmu[out]]:
                raise Failure(f"setting input {name} without a step changed output {out} from {before[out]!r} to "
                               f"{after[out]!r}, but {out} does not declare a dependency on {name}",
                               {"input": name, "output": out, "before": before[out], "after": after[out]})
        inst.set({name: current})
    facts.append(f"{len(inputs)} inputs set without a step: only declared dependencies move")
    inst.free()
    # in Initialization Mode: move each parameter
    probe("structure: parameters moved in initialization mode")
    inst = kit.open("structure")
    for status in (inst.call(inst.fmu.setupExperiment, startTime=0.0), inst.call(inst.fmu.enterInitializationMode)):
        if status != fmi2OK:
            raise Failure(f"entering initialization mode gave {status_name(status)}: "
                           f"{inst.last_error() or 'no message'}")
    base = inst.outputs()
    moves = _valid_moves(kit)
    defaults = core.PassivityParams()
    for name, value in moves:
        inst.set({name: value})
        moved = inst.outputs()
        inst.set({name: getattr(defaults, name)})
        for out in outputs:
            if kit.equal(base[out], moved[out]):
                continue
            listed = initial_deps.get(fmu[out])
            if initial[fmu[out]] == "exact" or listed is None or fmu[name] not in listed:
                raise Failure(f"in initialization mode, {name} = {value!r} changed output {out} from {base[out]!r} "
                               f"to {moved[out]!r}, but {out} is initial=\"{initial[fmu[out]]}\"" +
                               ("" if listed is None else f" with InitialUnknowns dependencies {sorted(listed)}"),
                               {"parameter": name, "output": out, "before": base[out], "after": moved[out]})
    facts.append(f"{len(moves)} parameters moved in initialization mode: only declared initial unknowns move")
    inst.free()
    return Result("structure", PASS, "; ".join(facts))


def _expect_error(label: str, status: int, inst) -> str:
    if status != fmi2Error:
        raise Failure(f"{label}: {status_name(status)}, FMI 2.0 means fmi2Error"
                       f"{' (' + inst.last_error() + ')' if inst.last_error() else ''}",
                       {"call": label, "status": status_name(status)})
    return f"{label}: fmi2Error"


def _flip_positions(size: int) -> list[int]:
    """Bit indices to flip in a blob of ``size`` bytes."""
    bits = list(range(min(size, _HEADER_BYTES) * 8))
    if size > _HEADER_BYTES:
        step = max(1, (size - _HEADER_BYTES) // _SPREAD_FLIPS)
        bits += [8 * byte + byte % 8 for byte in range(_HEADER_BYTES, size, step)]
    return bits


def status_codes(kit: Kit) -> Result:
    done = []
    cfg = next(c for c in kit.configs if c.name == "defaults")
    first = kit.inputs(kit.adapt(cases.random_sequence(81, 1, eps=0.1).samples)[0])

    probe("status_codes: fmi2DoStep out of sequence")
    i = kit.open("status")
    i.set(first)
    done.append(_expect_error("fmi2DoStep before initialisation",
                              i.call(i.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=1e-3), i))
    i.call(i.fmu.setupExperiment, startTime=0.0)
    i.call(i.fmu.enterInitializationMode)
    done.append(_expect_error("fmi2DoStep in initialization mode",
                              i.call(i.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=1e-3), i))
    i.free()
    i = kit.start(cfg, "status")
    i.call(i.fmu.terminate)
    done.append(_expect_error("fmi2DoStep after fmi2Terminate",
                              i.call(i.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=1e-3), i))
    i.free()

    fixed = [n for n in cases.PARAMETERS if n in kit.facts.fixed]
    if fixed:
        probe("status_codes: fixed parameter set after initialisation")
        i = kit.start(cfg, "status")
        value = getattr(core.PassivityParams(), fixed[0])
        done.append(_expect_error(f"fmi2Set of the fixed parameter {fixed[0]} after initialisation",
                                  i.set({fixed[0]: _other_value(value)}), i))
        i.free()

    invalid = next(((n, v) for n, v in _INVALID if n in kit.has), None)
    if invalid is not None:
        name, value = invalid
        probe(f"status_codes: {name} = {value!r} at fmi2ExitInitializationMode")
        i = kit.open("status")
        i.call(i.fmu.setupExperiment, startTime=0.0)
        i.set({name: value})
        i.call(i.fmu.enterInitializationMode)
        done.append(_expect_error(f"fmi2ExitInitializationMode with {name} = {value!r}",
                                  i.call(i.fmu.exitInitializationMode), i))
        i.set({name: getattr(core.PassivityParams(), name)})
        status = i.call(i.fmu.exitInitializationMode)
        if status != fmi2OK:
            raise Failure(f"after the refused {name} = {value!r}, a valid {name} and fmi2ExitInitializationMode gave "
                           f"{status_name(status)}: the refusal is not recoverable, so it should have been fmi2Fatal")
        done.append("then a valid value: fmi2OK")
        i.free()

    probe("status_codes: another FMU's GUID")
    other = "{00000000-0000-4000-8000-000000000000}" if kit.facts.guid != "{00000000-0000-4000-8000-000000000000}" \
        else "{11111111-1111-4111-8111-111111111111}"
    messages = []
    try:
        fmu, _callbacks = instantiate_logged(guid=other, unzip_dir=kit.facts.unzip_dir,
                                             model_identifier=kit.facts.model_identifier, instance_name="wrong_guid",
                                             logging_on=True, on_log=lambda s, c, t: messages.append((s, c, t)),
                                             fmi_version=kit.facts.fmi_version)
    except Exception:  # fmpy raises when fmi2Instantiate returns NULL: refused
        done.append("another GUID refused by fmi2Instantiate")
    else:
        fmu.freeInstance()
        raise Failure(f"fmi2Instantiate accepted the GUID {other}, not the FMU's {kit.facts.guid}")

    if kit.facts.can_serialize_state:
        done.append(_bit_flips(kit, cfg))
    else:
        done.append("no serialised state (canSerializeFMUstate false)")

    null = [t for s, c, t in messages if c is None] + [
        t for inst in kit._instances for c, (s, t) in zip(inst.categories, inst.messages, strict=True) if c is None]
    if null:
        raise Failure(f"a log message with a NULL category (FMI 2.0 requires one): {null[0]!r}")
    return Result("status_codes", PASS, f"{len(done)} refusals with the status FMI 2.0 means; every message has "
                  f"a category", details=done)


def _bit_flips(kit: Kit, cfg) -> str:
    samples = kit.adapt(cases.random_sequence(82, 40, eps=cfg.params().eps, with_hc="f_hc" in kit.has).samples)
    probe("status_codes: single-bit flips of a serialised state")
    inst = kit.start(cfg, "flips")
    head = kit.run(inst, samples[:20])
    if any(isinstance(o, int) for o in head):
        raise Failure(f"fmi2DoStep refused a valid sample: {inst.last_error() or 'no message'}")
    state = inst.fmu.getFMUstate()
    blob = bytes(inst.fmu.serializeFMUstate(state))
    inst.fmu.freeFMUstate(state)
    before = inst.outputs()
    accepted = []
    bits = _flip_positions(len(blob))
    for bit in bits:
        flipped = bytearray(blob)
        flipped[bit // 8] ^= 1 << (bit % 8)
        try:
            restored = inst.fmu.deSerializeFMUstate(bytes(flipped))
        except Exception:  # noqa: BLE001 - refused at deserialisation: fine
            continue
        status = inst.call(inst.fmu.setFMUstate, restored)
        inst.fmu.freeFMUstate(restored)
        if status == fmi2OK:
            accepted.append(bit)
            break
    if accepted:
        raise Failure(f"a serialised state with bit {accepted[0]} (byte {accepted[0] // 8}) flipped was accepted by "
                       f"fmi2SetFMUstate: a corrupt state changes the instance silently (give the blob a checksum)",
                       {"bit": accepted[0], "blob_bytes": len(blob)})
    if inst.outputs() != before:
        raise Failure("the refused corrupt states changed the instance's outputs")
    tail = kit.run(inst, samples[20:])
    plain = kit.start(cfg, "flips_plain")
    expected = kit.run(plain, samples)[20:]
    kit.compare(expected, tail, samples[20:], config=cfg, sequence="continued after the refused corrupt states",
                first=20, bitwise=True, inst=inst)
    return f"{len(bits)} single-bit flips of a {len(blob)}-byte state refused, the run continues undisturbed"


def logging_off(kit: Kit) -> Result:
    invalid = next(((n, v) for n, v in _INVALID if n in kit.has), None)
    if invalid is None:
        return Result("logging_off", SKIP, "the FMU has none of the parameters the kit can make invalid")
    name, value = invalid
    probe(f"logging_off: {name} = {value!r} with loggingOn = fmi2False")
    messages = []
    fmu, _callbacks = instantiate_logged(guid=kit.facts.guid, unzip_dir=kit.facts.unzip_dir,
                                         model_identifier=kit.facts.model_identifier, instance_name="quiet",
                                         logging_on=False, on_log=lambda s, c, t: messages.append((s, c, t)),
                                         fmi_version=kit.facts.fmi_version)
    vr, kind = kit.facts.value_references[name], kit.facts.types[name]
    fmu.setupExperiment(startTime=0.0)
    setter = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}[kind]
    setter([vr], [value])
    fmu.enterInitializationMode()
    status = call(fmu.exitInitializationMode)
    fmu.freeInstance()
    if status == fmi2OK:
        raise Failure(f"{name} = {value!r} accepted by fmi2ExitInitializationMode (see bad_parameters)")
    errors = [t for s, c, t in messages if s >= fmi2Error]
    if not errors:
        raise Failure(f"fmi2ExitInitializationMode refused {name} = {value!r} ({status_name(status)}) with logging "
                       f"off and sent no message: the user never learns why",
                       {"messages": [(s, c, t) for s, c, t in messages]})
    if name not in errors[0]:
        raise Failure(f"the message for the refused {name} = {value!r} does not name it: {errors[0]!r}")
    return Result("logging_off", PASS, f"with logging off the refusal of {name} = {value!r} is delivered: "
                  f"{errors[0][:120]}")


def numbers_parse(kit: Kit) -> Result:
    from tdpa.build.model_structure import unparsable_numbers

    text = (Path(kit.facts.unzip_dir) / "modelDescription.xml").read_bytes()
    problems = unparsable_numbers(text)
    if problems:
        raise Failure(f"{problems[0]}" + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""),
                       {"problems": problems})
    count = sum(1 for e in ET.fromstring(text).iter() for a in e.attrib if a in _numeric())
    return Result("numbers_parse", PASS, f"{count} numeric attributes read back as written")


def _numeric():
    from tdpa.build.model_structure import NUMERIC_ATTRIBUTES

    return NUMERIC_ATTRIBUTES


CHECKS = {"structure": structure, "status_codes": status_codes, "logging_off": logging_off,
          "numbers_parse": numbers_parse}
