"""Atomic writes, and one job at a time per output.

:func:`atomic_path`: nothing half-written is ever left at an output path.

:func:`exclusive_job`: a job killed with its Snakemake (SIGKILL) runs on as an orphan, and the
rerun would start a second job on the same output beside it. A long rule's script therefore
holds the lock of its output for its whole run: a POSIX lock (``fcntl.lockf``, released by the
kernel when its process ends) on the sibling ``<output>.lock``, which holds ``<pid> <host>``. A job
that finds the lock held by a process of its own host stops it (SIGTERM, then SIGKILL after
:data:`STOP_GRACE_S`; the earlier job's output would be replaced anyway), and waits for one of
another host (a cluster job) to end. Under the lock it removes what an earlier job left: the
temporary siblings ``<output>.tmp``, ``<output>.work`` and :func:`atomic_path`'s.
"""

import errno
import fcntl
import logging
import os
import shutil
import signal
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = [
    "STOP_GRACE_S",
    "atomic_path",
    "exclusive_job",
    "stale_siblings",
    "temporary_path",
    "write_error",
]

log = logging.getLogger(__name__)

STOP_GRACE_S = 30.0  # seconds a stopped earlier job has to end after SIGTERM, before SIGKILL
_POLL_S = 0.1
_COLLISIONS = {errno.EEXIST, errno.ENOENT, errno.ENOTEMPTY}


def temporary_path(path: str | os.PathLike) -> Path:
    """The temporary sibling :func:`atomic_path` writes ``path`` to (same suffix)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp{path.suffix}")


def _remove(path: Path) -> None:
    """Remove the file or folder ``path`` where it exists."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def write_error(error: OSError, path: Path, temporary: Path) -> OSError:
    """The error to raise for ``error`` while writing ``path`` through ``temporary``: ``error``
    itself where it names its file, else one naming ``path`` and the likely cause."""
    if error.errno is None:  # our own checks name their file; NumPy's short write does not
        if str(temporary) in str(error) or str(path) in str(error):
            return error
        return OSError(f"writing {path} failed: {error} (disk full or not writable?)")
    names = [str(name) for name in (error.filename, error.filename2) if name is not None]
    if error.errno in _COLLISIONS and any(name.startswith(str(temporary)) for name in names):
        return OSError(
            error.errno,
            f"writing {path} failed: {error.strerror}: {names[0]}; another run may be writing "
            "the same output (run one Snakemake per working directory, without --nolock)",
        )
    return OSError(
        error.errno, f"writing {path} failed: {error.strerror} (disk full or not writable?)"
    )


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` (:func:`temporary_path`) to write; on success it
    replaces ``path``, on failure it is removed. Works for files and folders.

    An ``OSError`` that does not name its file (a system error such as ENOSPC or EFBIG on a full
    disk, NumPy's ``737280 requested and 307072 written``) is raised again naming ``path``; a
    temporary that vanished or appeared meanwhile is reported as another run writing the same
    output."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = temporary_path(path)
    try:
        yield temporary
        os.replace(temporary, path)
    except OSError as error:
        raised = write_error(error, path, temporary)
        if raised is error:
            raise
        raise raised from error
    finally:
        _remove(temporary)


def stale_siblings(output: str | os.PathLike) -> list[Path]:
    """The temporary siblings of ``output`` a killed job may leave: ``<output>.tmp``,
    ``<output>.work`` and :func:`temporary_path`'s."""
    output = Path(output)
    return [output.with_name(f"{output.name}.{kind}") for kind in ("tmp", "work")] + [
        temporary_path(output)
    ]


def _try_lock(lock_path: Path) -> int | None:
    """A descriptor of ``lock_path`` holding its lock, or ``None`` while another process holds
    it. A lock taken on a file its last holder has just removed is let go and taken again."""
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            os.close(fd)
            if error.errno in (errno.EACCES, errno.EAGAIN):
                return None
            raise OSError(
                error.errno, f"cannot lock {lock_path}: {error.strerror} (no locks on this disk?)"
            ) from error
        try:
            current = os.stat(lock_path)
        except FileNotFoundError:
            current = None
        held = os.fstat(fd)
        if current is not None and (current.st_ino, current.st_dev) == (held.st_ino, held.st_dev):
            return fd
        os.close(fd)


def _holder(lock_path: Path) -> tuple[int, str] | None:
    """``(pid, host)`` written in ``lock_path`` by its holder, ``None`` while unreadable."""
    try:
        pid, host = lock_path.read_text().split()
        return int(pid), host
    except (OSError, ValueError):
        return None


def _stop(pid: int, output: Path, signalled: dict[int, tuple[int, float]]) -> None:
    """Send the process ``pid`` holding the lock of ``output`` SIGTERM, SIGKILL when it is still
    there :data:`STOP_GRACE_S` later; ``RuntimeError`` when it outlives that too or cannot be
    signalled. ``signalled``: the signal sent so far to each pid and when."""
    sent, since = signalled.get(pid, (0, time.monotonic()))
    waited = time.monotonic() - since
    if sent == signal.SIGKILL and waited > STOP_GRACE_S:
        raise RuntimeError(f"process {pid} writing {output} survives SIGKILL; stop it by hand")
    if sent == signal.SIGTERM and waited > STOP_GRACE_S:
        log.warning("process %d still holds the lock of %s; sending SIGKILL", pid, output)
        sent = signal.SIGKILL
    elif sent == 0:
        log.warning(
            "stopping process %d (SIGTERM): an earlier job writing %s, left running by a killed "
            "Snakemake or started by another run; this job replaces its output", pid, output,
        )  # fmt: skip
        sent = signal.SIGTERM
    else:
        return
    try:
        os.kill(pid, sent)
    except ProcessLookupError:
        pass
    except PermissionError:
        raise RuntimeError(
            f"{output} is being written by process {pid} of another user; stop it or wait"
        ) from None
    signalled[pid] = (sent, time.monotonic())


def _take_lock(lock_path: Path, output: Path) -> int:
    """A descriptor holding the lock ``lock_path`` of ``output``, once its holder (a process
    of this host seen twice in a row, so never a pid read while the lock changed hands) is
    stopped, or one of another host has ended."""
    here = socket.gethostname()
    signalled: dict[int, tuple[int, float]] = {}
    seen, waiting = None, False
    while (fd := _try_lock(lock_path)) is None:
        holder = _holder(lock_path)
        if holder is not None and holder == seen and holder[1] == here:
            _stop(holder[0], output, signalled)
        elif holder is not None and holder[1] != here and not waiting:
            log.info("waiting for process %d on %s, which writes %s", *holder, output)
            waiting = True
        seen = holder
        time.sleep(_POLL_S)
    return fd


@contextmanager
def exclusive_job(output: str | os.PathLike) -> Iterator[None]:
    """Hold the lock of ``output`` while the block runs (module docstring): an earlier job on
    it is stopped first, its temporary siblings (:func:`stale_siblings`) are removed. The lock
    file is removed at the end; ``output`` itself is left alone."""
    output = Path(output)
    lock_path = output.with_name(f"{output.name}.lock")
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    fd = _take_lock(lock_path, output)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        for stale in stale_siblings(output):
            if stale.exists() or stale.is_symlink():
                log.info("removing %s, left by an earlier job", stale)
                _remove(stale)
        yield
    finally:
        lock_path.unlink(missing_ok=True)
        os.close(fd)
