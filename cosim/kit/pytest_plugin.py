"""pytest plugin ``tdpa`` (entry point ``pytest11``): ``pytest --tdpa-fmu PATH`` runs the
conformance kit on a passivity-controller FMU, one test per check.

Without ``--tdpa-fmu`` the plugin only adds its options: it imports nothing beyond pytest and
adds no test, fixture or hook behaviour, so it costs nothing in any other pytest run.

    pytest --tdpa-fmu models/PassivityController.fmu --tdpa-only
    pytest --tdpa-fmu a.fmu --tdpa-fmu b.fmu --tdpa-map v=velocity,f_ve=F_env,f_out=F_cmd
    pytest --tdpa-fmu my.fmu --tdpa-configs pc,reset,clip --tdpa-rtol 1e-12
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # annotations only: at run time the plugin imports nothing beyond pytest
    from _pytest._code.code import TerminalRepr

    from .checks import Result
    from .runner import Prepared


def pytest_addoption(parser) -> None:
    group = parser.getgroup("tdpa", "tdpa conformance kit for passivity-controller FMUs")
    group.addoption("--tdpa-fmu", action="append", default=[], metavar="PATH",
                    help="run the conformance kit on this controller FMU (repeatable); one test per check")
    group.addoption("--tdpa-map", default=None, metavar="KIT=FMU,...",
                    help="the FMU's names for the kit's variables, e.g. v=velocity,f_ve=F_env,f_hc=F_hc,f_out=F_cmd")
    group.addoption("--tdpa-configs", default=None, metavar="GROUP,...",
                    help="configuration groups the FMU supports (default auto: every group it has the variables "
                         "for): pc, reset, pairing, reset_mode, reset_signal, reset_order, noise, clip, v_min, "
                         "a_max, and the opt-in time (wrong currentCommunicationPoint refused)")
    group.addoption("--tdpa-rtol", type=float, default=0.0, metavar="R",
                    help="relative tolerance of the numbers check (default 0: bit-exact FMUs)")
    group.addoption("--tdpa-atol", type=float, default=0.0, metavar="A",
                    help="absolute tolerance of the numbers check (default 0)")
    group.addoption("--tdpa-assume", default=None, metavar="PARAMETER=VALUE,...",
                    help="parameters the FMU does not expose, with the values it has built in, e.g. reset_enabled=true")
    group.addoption("--tdpa-checks", default=None, metavar="NAME,...",
                    help="run only these checks (default: all)")
    group.addoption("--tdpa-only", action="store_true", default=False,
                    help="with --tdpa-fmu: run the kit's tests only, deselecting the collected ones")


class KitCheckFailed(Exception):
    """A conformance check failed; its report lines are the message."""


class KitFmu(pytest.Collector):
    """The kit's tests for one FMU (``tdpa_kit[PATH]``)."""

    def __init__(self, *, fmu: str, kit_options, names, checks, **kwargs):
        super().__init__(**kwargs)
        self.fmu, self.kit_options, self.names, self.checks = fmu, kit_options, names, checks
        self._prepared = None
        self._results: dict | None = None

    def prepared(self) -> Prepared:
        if self._prepared is None:
            from .runner import Prepared

            self._prepared = Prepared(self.fmu, names=self.names, options=self.kit_options)
            self.config.add_cleanup(self._prepared.close)
        return self._prepared

    def result(self, check: str) -> Result:
        """The result of ``check``. The first call runs every selected check of this FMU side by
        side (each in its own probe process, one per core), as ``tdpa check`` does."""
        if self._results is None:
            import concurrent.futures
            import os

            wanted = [i.name for i in self.session.items if isinstance(i, KitCheck) and i.parent is self]
            prepared = self.prepared()
            with concurrent.futures.ThreadPoolExecutor(max(1, min(len(wanted), os.cpu_count() or 1))) as pool:
                self._results = dict(zip(wanted, pool.map(prepared.run, wanted), strict=True))
        if check not in self._results:
            self._results[check] = self.prepared().run(check)
        return self._results[check]

    def collect(self) -> list[KitCheck]:
        return [KitCheck.from_parent(self, name=check) for check in self.checks]


class KitCheck(pytest.Item):
    """One check of the kit on one FMU."""

    def runtest(self) -> None:
        from .report import format_result

        result = self.parent.result(self.name)
        self.user_properties.append(("tdpa_kit", result.to_dict()))
        if result.status == "skip":
            pytest.skip(f"{self.name}: {result.summary}")
        if result.status == "fail":
            raise KitCheckFailed("\n".join(format_result(result)))

    def repr_failure(self, excinfo, style=None) -> str | TerminalRepr:
        if isinstance(excinfo.value, KitCheckFailed):
            return f"tdpa kit, {self.parent.fmu}:\n{excinfo.value}"
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self) -> tuple[Path, None, str]:
        return self.path, None, f"tdpa_kit[{self.parent.fmu}]::{self.name}"


@pytest.hookimpl(tryfirst=True)  # before -k/-m deselection, so they apply to the kit's tests too
def pytest_collection_modifyitems(session, config, items) -> None:
    fmus = config.getoption("tdpa_fmu")
    if not fmus:
        return
    from .checks import Options
    from .registry import CHECK_NAMES
    from .runner import parse_assume, parse_configs, parse_map

    try:
        names = parse_map(config.getoption("tdpa_map"))
        configs = parse_configs(config.getoption("tdpa_configs"))
        assume = parse_assume(config.getoption("tdpa_assume"))
        checks = CHECK_NAMES
        if config.getoption("tdpa_checks"):
            checks = tuple(c.strip() for c in config.getoption("tdpa_checks").split(",") if c.strip())
            unknown = [c for c in checks if c not in CHECK_NAMES]
            if unknown:
                raise ValueError(f"--tdpa-checks: unknown check(s) {', '.join(unknown)}; "
                                 f"known: {', '.join(CHECK_NAMES)}")
    except ValueError as err:
        raise pytest.UsageError(str(err)) from None
    options = Options(rtol=config.getoption("tdpa_rtol"), atol=config.getoption("tdpa_atol"), configs=configs,
                      assume=assume)
    kit_items = []
    for fmu in fmus:
        # nodeid tdpa_kit[PATH]::check; the FMU file is the node's path, so reports show it
        node = KitFmu.from_parent(session, name=f"tdpa_kit[{fmu}]", nodeid=f"tdpa_kit[{fmu}]",
                                  path=Path(fmu).resolve(), fmu=fmu, kit_options=options, names=names,
                                  checks=checks)
        kit_items += node.collect()
    if config.getoption("tdpa_only") and items:
        config.hook.pytest_deselected(items=list(items))
        items.clear()
    items.extend(kit_items)
