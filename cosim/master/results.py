"""Result arrays and the project's one CSV format, for results and for tables.

A run's result is a NumPy structured array (:func:`result_dtype`): row 0 the values after
initialisation, row k those at ``t_k``.

Every CSV the project writes (a run's result, a sweep table, a model's ``reference.csv``) has a
header of quoted column names and one line a row. Floats are written as their shortest
round-trip representation (``repr``: ``0.003``, never ``0.0030000000000000001``), which reads
back bit-exactly; Booleans as ``1``/``0`` (which FMPy's ``read_csv`` reads too); an empty cell is
a missing value; text cells are quoted when they need it (``csv`` module rules).

- :func:`write_csv` / :func:`read_csv`: a structured result array (``time`` first);
- :func:`write_table` / :func:`read_table`: rows of ``{column: value}`` (numbers, Booleans, text
  or None), e.g. a sweep table.
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence, Union

import numpy as np

__all__ = ["result_dtype", "format_cell", "parse_cell", "CsvWriter", "write_csv", "read_csv", "write_table",
           "read_table", "header_line"]

PathLike = Union[str, os.PathLike]


def result_dtype(columns) -> np.dtype:
    """The result array's dtype: ``time``, then one column ``"instance.variable"`` per recorded
    ``(instance, variable)``: float64 (Integer values are exact), bool for Booleans."""
    return np.dtype([("time", np.float64)] + [
        (f"{inst.name}.{var.name}", np.bool_ if var.type == "Boolean" else np.float64)
        for inst, var in columns])


def format_cell(value: Any) -> str:
    """One cell: None -> empty, bool -> ``1``/``0``, float -> shortest repr, else ``str``."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (float, np.floating)):
        return float.__repr__(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


def parse_cell(text: str) -> Any:
    """The inverse of :func:`format_cell` for numbers: empty -> None, an integer literal -> int,
    a float literal -> float, anything else stays text."""
    if text == "":
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def header_line(columns: Sequence[str]) -> str:
    """The header: quoted column names (FMPy style), comma-separated, with the newline."""
    return ",".join('"' + c.replace('"', '""') + '"' for c in columns) + "\n"


class CsvWriter:
    """Writes a structured result array to CSV in chunks (rows of the dtype given)."""

    def __init__(self, path: PathLike, dtype: np.dtype):
        self._file = open(path, "w", newline="\n")
        self._file.write(header_line(dtype.names))
        # %r of a Python float is its shortest round-trip repr; %d writes a bool as 1/0
        self._format = ",".join("%d" if dtype[n] == np.bool_ else "%r" for n in dtype.names)

    def write(self, rows: np.ndarray) -> None:
        if len(rows):
            self._file.write("\n".join(map(self._format.__mod__, rows.tolist())) + "\n")

    def close(self) -> None:
        self._file.close()


def write_csv(path: PathLike, result: np.ndarray) -> None:
    """Write a structured result array, the same format the master writes during a run."""
    writer = CsvWriter(os.fspath(path), result.dtype)
    try:
        writer.write(result)
    finally:
        writer.close()


def _header(path: PathLike) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader([f.readline()]), [])


def read_csv(path: PathLike, dtype: np.dtype | None = None) -> np.ndarray:
    """Read a result CSV (the master's, or FMPy's) into a structured array.

    Args:
        path: the CSV file: a header of quoted column names, then comma-separated numbers.
        dtype: the structured dtype to return (e.g. ``result.dtype`` of the run that wrote it,
            to get Boolean columns back as ``bool``); None: every column float64.

    Returns:
        A structured array with one field per column.
    """
    names = [n.strip() for n in _header(path)]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64)
    if dtype is None:
        dtype = np.dtype([(n, np.float64) for n in names])
    else:
        dtype = np.dtype(dtype)
        if list(dtype.names) != names:
            raise ValueError(f"{path}: columns {names} do not match dtype fields "
                             f"{list(dtype.names)}")
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {len(names)} header columns but {data.shape[1]} values a row")
    result = np.empty(data.shape[0], dtype=dtype)
    for j, name in enumerate(names):
        result[name] = data[:, j]
    return result


def table_line(columns: Sequence[str], row: Mapping[str, Any]) -> str:
    """One table row as a CSV line (with the newline)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([format_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def write_table(path: PathLike, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> Path:
    """Write rows of ``{column: value}`` (missing columns are empty cells); atomic replace."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        fh.write(header_line(columns))
        for r in rows:
            fh.write(table_line(columns, r))
    os.replace(tmp, path)
    return path


def read_table(path: PathLike, text_columns: Iterable[str] = ()) -> tuple[list[str], list[dict]]:
    """``(columns, rows)`` of a table written by :func:`write_table`; cells parsed with
    :func:`parse_cell` (``text_columns`` stay text, empty -> None). A last line cut short by a
    hard kill (fewer cells than the header) is ignored."""
    text_columns = set(text_columns)
    with Path(path).open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            return [], []
        rows = []
        for row in reader:
            if len(row) != len(header):
                continue
            rows.append({c: (v or None) if c in text_columns else parse_cell(v)
                         for c, v in zip(header, row, strict=False)})
    return header, rows
