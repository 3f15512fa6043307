"""A conformance kit for any exported passivity-controller FMU (PO/PC with the Kim & Hannaford reset).

``tdpa check PATH`` and ``pytest --tdpa-fmu PATH`` (the ``tdpa`` pytest plugin,
:mod:`tdpa.kit.pytest_plugin`) both run :func:`run_kit`: the model description, the numbers
against the reference core ``tdpa.fmu_src.tdpa_passivity_core`` (the module the project's own
FMUs are built from), passivity, bad inputs, bad parameters, FMU state, lifecycle and step sizes,
and what a strict importer relies on (:mod:`tdpa.kit.strict`: model structure, status codes,
errors with logging off, numbers a C parser reads).
Each check that loads the FMU runs in its own process. Nothing is imported here until it is used,
so loading the pytest plugin costs nothing.
"""
from __future__ import annotations

__all__ = ["run_kit", "parse_map", "parse_configs", "Options", "CHECK_NAMES", "format_report", "report_json"]


def __getattr__(name):
    if name in ("run_kit", "parse_map", "parse_configs", "Report"):
        from . import runner
        return getattr(runner, name)
    if name in ("Options", "Result"):
        from . import checks
        return getattr(checks, name)
    if name in ("CHECK_NAMES", "DESCRIPTIONS"):
        from . import registry
        return getattr(registry, name)
    if name in ("format_report", "report_json"):
        from . import report
        return getattr(report, name)
    raise AttributeError(f"module 'tdpa.kit' has no attribute {name!r}")
