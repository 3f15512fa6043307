"""The 3-axis FMUs (``PassivityController3``, ``ExcaliburBlocks``): built by the pythonfmu step
(:func:`tdpa.build.fmus.build_pythonfmu`) with their readmes
(:func:`tdpa.build.multiaxis_readmes.multiaxis_readme_text`)."""
from __future__ import annotations

from pathlib import Path

from tdpa.build.common import MULTIAXIS_FMU_NAMES
from tdpa.build.fmus import build_pythonfmu
from tdpa.build.multiaxis_readmes import multiaxis_readme_text

__all__ = ["write_multiaxis_readmes", "build_multiaxis_fmus"]

def write_multiaxis_readmes(out_dir: Path | str = "models") -> dict[str, Path]:
    """Write ``out_dir/<name>/readme.md`` of both 3-axis FMUs (only when the text changed)."""
    written = {}
    for name in MULTIAXIS_FMU_NAMES:
        path = Path(out_dir) / name / "readme.md"
        path.parent.mkdir(parents=True, exist_ok=True)
        text = multiaxis_readme_text(name)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written[name] = path
    return written


def build_multiaxis_fmus(out_dir: Path | str = "models", *, force: bool = False) -> dict[str, Path]:
    """Build both 3-axis FMUs into ``out_dir`` (when stale or ``force``) and write their readmes;
    returns ``{name: path}``."""
    built = build_pythonfmu(out_dir, names=MULTIAXIS_FMU_NAMES, force=force)
    write_multiaxis_readmes(out_dir)
    return built
