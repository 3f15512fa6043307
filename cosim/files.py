"""Build outputs: atomic writes, reproducible zip entries, the stored build hash, XML literals."""
from __future__ import annotations

import os
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_output", "HASH_ENTRY", "ZIP_DATE", "stored_hash", "xml_literal"]

HASH_ENTRY = "resources/build_hash.txt"  # the hash of what a package was built from
ZIP_DATE = (2001, 1, 1, 0, 0, 0)  # fixed entry time stamps: same inputs, same bytes


def stored_hash(path: Path | str, entry: str = HASH_ENTRY) -> str | None:
    """The build hash stored in the zip file ``path`` (an FMU or SSP), or None when there is
    none (a missing, unreadable or foreign file)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.read(entry).decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def xml_literal(value) -> str:
    """A start or attribute value as XML text: ``true``/``false``, floats as their shortest
    round-trip repr, integers as digits."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


@contextmanager
def atomic_output(path: Path | str) -> Iterator[str]:
    """Yield the name of a temporary file next to ``path``; when the block succeeds it replaces
    ``path`` (with the permissions of a normally created file), when it raises it is removed and
    ``path`` is left as it was."""
    path = Path(path)
    fd, partial = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        yield partial
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(partial, 0o666 & ~umask)  # mkstemp made it private
        os.replace(partial, path)
    finally:
        if os.path.exists(partial):
            os.remove(partial)
