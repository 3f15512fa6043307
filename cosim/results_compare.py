"""Whether two results folders of the main job hold the same tables, whichever FMUs made them.

Every table ``tdpa paper`` writes (``*.csv``, ``*.md``, ``*.json``) is compared byte for byte,
except a sweep table's columns that say how the run went rather than what it gave (its wall time
``run_s`` and ``worker``, :data:`tdpa.sweep.table.TRAILING_COLUMNS` but ``error``): the pythonfmu
and the native FMUs' runs must agree in everything else. Figures are not compared.
"""
from __future__ import annotations

import csv
from pathlib import Path

from tdpa.sweep.table import TRAILING_COLUMNS

__all__ = ["TABLE_SUFFIXES", "differing_tables"]

TABLE_SUFFIXES = (".csv", ".md", ".json")
_HOW_IT_RAN = tuple(c for c in TRAILING_COLUMNS if c != "error")


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    keep = [j for j, name in enumerate(rows[0] if rows else []) if name not in _HOW_IT_RAN]
    return [[r[j] for j in keep] for r in rows]


def differing_tables(a: Path | str, b: Path | str) -> list[str]:
    """The names of the tables in folder ``a`` that differ from (or are missing in) ``b``, and of
    those only in ``b``; ``[]`` when every table is the same."""
    a, b = Path(a), Path(b)
    names = {p.name for folder in (a, b) for p in folder.iterdir() if p.suffix in TABLE_SUFFIXES}
    differ = []
    for name in sorted(names):
        pa, pb = a / name, b / name
        if not (pa.exists() and pb.exists()):
            differ.append(name)
        elif name.endswith(".csv") and _rows(pa) != _rows(pb):
            differ.append(name)
        elif not name.endswith(".csv") and pa.read_bytes() != pb.read_bytes():
            differ.append(name)
    return differ
