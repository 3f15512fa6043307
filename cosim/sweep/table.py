"""The sweep's result table: one tidy row per run, in the project's one CSV format.

Columns: ``scenario``, ``stop_time_s``, ``coupling``, every parameter, every scalar metric of
:meth:`tdpa.metrics.RunMetrics.scalars`, ``error`` (empty unless the run failed), ``run_s`` (wall
time of the run) and ``worker``. Rows are appended as runs finish (so an interrupted sweep keeps
them) and the table is rewritten in point order at the end (and written as Parquet when
``pyarrow`` is installed). The CSV is :mod:`tdpa.master.results`'s: shortest round-trip floats,
Booleans as ``1``/``0``, empty cells for missing values.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Mapping, Sequence

from tdpa.master.results import header_line, table_line, write_table
from tdpa.master.results import read_table as _read_table
from tdpa.metrics import RunMetrics
from tdpa.sweep.points import row_key

__all__ = ["METRIC_COLUMNS", "KEY_COLUMNS", "TRAILING_COLUMNS", "TEXT_COLUMNS", "columns",
           "read_table", "write_table", "table_key", "header_line", "table_line", "write_parquet"]

METRIC_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(RunMetrics) if f.name != "po_end_of_episode_J")
KEY_COLUMNS = ("scenario", "stop_time_s", "coupling")
TRAILING_COLUMNS = ("error", "run_s", "worker")
TEXT_COLUMNS = frozenset({"scenario", "coupling", "error", "worker"})


def columns(param_names: Sequence[str]) -> list[str]:
    """The table's columns for a sweep over ``param_names``."""
    return [*KEY_COLUMNS, *param_names, *METRIC_COLUMNS, *TRAILING_COLUMNS]


def read_table(path: Path | str) -> tuple[list[str], list[dict]]:
    """``(columns, rows)`` of a sweep table, cells parsed back (empty -> None, numbers -> int or
    float; scenario, coupling, error and worker stay text)."""
    return _read_table(path, TEXT_COLUMNS)


def table_key(row: Mapping, param_names: Sequence[str]) -> tuple:
    """The resume key of a table row (:func:`tdpa.sweep.points.row_key`)."""
    return row_key(row["scenario"], row["stop_time_s"], row["coupling"], row, param_names)


def write_parquet(path: Path, columns: Sequence[str], rows: Sequence[Mapping]) -> Path | None:
    """The table as ``path.with_suffix('.parquet')`` when pyarrow is installed, else None."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
    out = path.with_suffix(".parquet")
    pq.write_table(table, out)
    return out
