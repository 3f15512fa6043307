"""What the probe server (:mod:`tdpa.kit.probe`) computes once, before it forks any probe: the
closed-loop recordings of the ``numbers`` and ``passivity`` checks at the default length (the
cores alone, no FMU). Every probe inherits them instead of running the three closed loops again;
a probe with another ``scenario_time_s`` computes its own."""
from __future__ import annotations

from .cases import scenario_sequences
from .checks import Options

RECORDINGS = scenario_sequences(Options().scenario_time_s)
