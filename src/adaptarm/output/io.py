"""Atomic file output: write to a temporary file in the same folder, then rename into place.

A crash or Ctrl-C leaves either the old file or the complete new one, never a truncated one.
:func:`held_lock` is the one exclusive lock file of the package (a sweep's folder, a server's
socket).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from adaptarm.output.outputs import check_output_file, file_mode, os_error

__all__ = [
    "atomic_file",
    "atomic_savefig",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "held_lock",
    "read_text_capped",
]


def read_text_capped(path: str | Path, field: str, max_bytes: int) -> str:
    """The UTF-8 text of ``path``, refused before reading past ``max_bytes`` (one-line errors).

    The size is checked on ``stat`` and again on the read (a FIFO or ``/dev/zero`` lies about
    its size), so no input costs more memory than its cap.
    """
    from adaptarm.base.errors import ConfigError

    path = Path(path)
    cap = f"{max_bytes / 2**20:g} MiB"
    if not path.is_file():
        raise ConfigError(field, f"file not found or not a regular file: {path}")
    try:
        if path.stat().st_size > max_bytes:
            raise ConfigError(field, f"{path.name} is larger than {cap} ({path.stat().st_size} bytes)")
        with path.open("rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise ConfigError(field, f"cannot read {path}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise ConfigError(field, f"{path.name} is larger than {cap}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(field, f"{path.name} is not a UTF-8 text file") from None


@contextlib.contextmanager
def atomic_file(path: Path) -> Iterator[BinaryIO]:
    """A binary file that appears at ``path`` only when the ``with`` block ends without error.

    Written to a temporary file in the same folder with mode ``0666`` less the umask, flushed,
    synced and renamed into place. A failure of the file system (read-only, full, not a
    folder) is a one-line :class:`~adaptarm.base.errors.ConfigError` naming the path; the old
    file, if any, is untouched, and no temporary file is left.
    """
    path = Path(path)
    check_output_file(path, str(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise os_error(str(path), path, exc) from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), file_mode())
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise os_error(str(path), path, exc) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_file`)."""
    with atomic_file(path) as f:
        f.write(data)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically (NaN becomes null)."""
    atomic_write_text(path, json.dumps(_clean(obj), indent=2) + "\n")


def _clean(obj: Any) -> Any:
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _clean(obj.tolist())
    return obj


def atomic_savefig(fig, path: Path, **kwargs) -> None:
    """Save a matplotlib figure atomically (format from the suffix)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", **kwargs)
    atomic_write_bytes(Path(path), buf.getvalue())


@contextlib.contextmanager
def held_lock(lock: Path, field: str, busy: str, *, mode: int = 0o644) -> Iterator[int]:
    """Hold an exclusive ``flock`` on the file ``lock`` (made if missing); yields its descriptor.

    Raises :class:`~adaptarm.base.errors.ConfigError` on ``field``: ``busy`` when another
    process holds it, the OS's reason when the file cannot be opened. The lock goes when the
    block ends, or with the last process holding the descriptor (a fork keeps it until it
    closes it).
    """
    import fcntl

    from adaptarm.base.errors import ConfigError

    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, mode)
    except OSError as exc:
        raise ConfigError(field, f"cannot write {lock}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(field, busy) from None
        yield fd
    finally:
        os.close(fd)
