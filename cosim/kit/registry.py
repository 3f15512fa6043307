"""Every check of the kit, in report order: those of :mod:`tdpa.kit.checks` (the algorithm and
the FMI basics) and of :mod:`tdpa.kit.strict` (what a strict importer relies on)."""
from __future__ import annotations

from . import checks, strict
from .checks import Kit, Result

__all__ = ["DESCRIPTIONS", "CHECKS", "CHECK_NAMES", "run_check"]

DESCRIPTIONS = {**checks.DESCRIPTIONS, **strict.DESCRIPTIONS}
CHECKS = {**checks.CHECKS, **strict.CHECKS}
CHECK_NAMES = tuple(DESCRIPTIONS)


def run_check(name: str, kit: Kit) -> Result:
    """Run the FMU-loading check ``name`` of :data:`CHECKS` (:func:`tdpa.kit.checks.run_check`)."""
    return checks.run_check(name, kit, CHECKS)
