"""Atomic writes: nothing half-written is ever left at an output path."""

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path"]


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` (same suffix) to write; on success it replaces
    ``path``, on failure it is removed. Works for files and folders.

    An ``OSError`` of the system (e.g. ENOSPC or EFBIG on a full disk, whose message names no
    file) is raised again naming ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        yield temporary
        os.replace(temporary, path)
    except OSError as error:
        if error.errno is None:  # raised by our own checks, with its message
            raise
        raise OSError(
            error.errno, f"writing {path} failed: {error.strerror} (disk full or not writable?)"
        ) from error
    finally:
        if temporary.is_dir():
            shutil.rmtree(temporary)
        elif temporary.exists():
            temporary.unlink()
