"""Where an input may lead. An NRRD header's detached data file is one file in the header's
folder: no absolute path, no `..`, no link out of it. With an input root (the gateway gives its
data directory), every input and every file a DICOM folder holds resolves inside the root; a link
out of it is refused, not followed."""
from __future__ import annotations

from pathlib import Path


def resolved(path: Path) -> Path | None:
    """The path with every link followed, or None for a loop or a chain too long to follow."""
    try:
        return path.resolve()
    except (OSError, ValueError, RuntimeError, RecursionError):  # ValueError: a NUL in it
        return None


def inside(path: Path, root: Path) -> bool:
    """Whether `path` resolves inside `root` (itself resolved)."""
    real = resolved(path)
    return real is not None and real.is_relative_to(root)


def data_file_problem(header: Path, name: str) -> str | None:
    """What is wrong with a detached header's data file, before anything opens it, or None."""
    where = f"{header}: data file '{name[:200]}'"
    if name == "LIST" or name.startswith("LIST ") or "%" in name:
        return f"{where}: data split over several files is not supported"
    if Path(name).is_absolute() or name.startswith("~"):
        return f"{where} is an absolute path; it must be a file beside the header"
    folder = resolved(header.parent)
    if folder is None or not inside(header.parent / name, folder):
        return f"{where} is outside the header's folder (.. or a link out of it)"
    if not (header.parent / name).is_file():  # a FIFO would hold the reader forever
        return f"{where} is missing or not a regular file"
    return None
