"""Writing build outputs so that no reader ever sees a half-written file."""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_output"]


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
