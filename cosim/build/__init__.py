"""Building the project's FMUs and packages (``tdpa build``).

- :mod:`tdpa.build.common`: what the steps share (names, units, errors, compiler, files);
- :mod:`tdpa.build.fmus`: the pythonfmu FMUs; :mod:`tdpa.build.pyhost` (with ``pyhost_shim.c``):
  the C loader that lets C hosts load them;
- :mod:`tdpa.build.native`, :mod:`tdpa.build.native_fmi3`: the native C FMUs (FMI 2.0, FMI 3.0) of any
  :mod:`tdpa.build.native_model` table (the controller's: :mod:`tdpa.build.native_facts`);
- :mod:`tdpa.build.ssp`, :mod:`tdpa.build.container`: the closed loop as an SSP package and as an
  FMI 3 container FMU;
- :mod:`tdpa.build.readmes`, :mod:`tdpa.build.reference_results`: each model's readme and
  reference results (the cores alone on fixed input sequences);
- :mod:`tdpa.build.reference`: the closed loop on the cores with no FMI in between;
- :mod:`tdpa.build.project`: :func:`build_fmus`, everything ``tdpa build`` writes;
  :func:`build_loop_fmus`, only the FMUs one closed loop uses.

Names are imported on first use, so ``import tdpa.build.common`` costs nothing else.
"""
from __future__ import annotations

import importlib

__all__ = ["build_fmus", "build_loop_fmus", "build_loop_packages", "FmuBuildError", "FMU_NAMES",
           "write_reference_results"]

_WHERE = {"build_fmus": "project", "build_loop_fmus": "project", "build_loop_packages": "project",
          "FmuBuildError": "common", "FMU_NAMES": "common", "write_reference_results": "reference_results"}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"tdpa.build.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'tdpa.build' has no attribute {name!r}")
