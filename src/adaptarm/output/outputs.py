"""Where adaptarm writes, and how: the one output-location policy.

- A scenario or sweep ``name`` becomes a folder name under ``runs/`` by default, so it must be
  a single safe path component (:func:`check_name`): no ``/``, no ``..``, no leading dot.
- Output goes under the output root unless ``--out`` names another place; an ``--out`` that is
  an existing file, or a folder that cannot be created or written, is refused *before* any
  work is done (:func:`check_output_file`, :func:`check_output_dir`).
- A run's files are replaced as one unit (:class:`StagedDir`): they are written into a hidden
  sibling folder, which is renamed into place only when complete. An existing target folder
  is replaced only if it is empty or was itself written by adaptarm (it holds the marker
  :data:`MARKER`), so ``--out ~`` can never wipe a home folder.
- No output is ever an input (:func:`check_apart`): every output file and folder of a command
  is compared, before anything is written, with every file it reads, through symbolic links,
  hard links and ``..``; a folder replaced as a whole must not hold an input, and two
  outputs must not be the same file.
- Files get the usual permissions (``0666`` less the umask), not ``mkstemp``'s ``0600``.

Operating-system failures (read-only or full file systems, ``/proc``) become one-line
:class:`~adaptarm.base.errors.ConfigError` naming the path.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import time
from pathlib import Path

from adaptarm.base.errors import ConfigError

__all__ = [
    "check_apart",
    "check_name",
    "check_output_dir",
    "check_output_file",
    "file_mode",
    "MARKER",
    "os_error",
    "STALE_STAGING_S",
    "StagedDir",
]

MARKER = ".adaptarm-run"
STALE_STAGING_S = 3600.0  # a staging folder this old was left by a killed run
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}")


def check_name(field: str, name: str, source: str | None = None) -> str:
    """``name`` if it is one safe path component (letters, digits, ``. _ + -``; 1-100 chars)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name in (".", ".."):
        raise ConfigError(
            field,
            f"{str(name)[:60]!r} is not a safe folder name: use 1-100 letters, digits, '.', '_', '+' "
            "or '-', starting with a letter or digit",
            source,
        )
    return name


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """Permissions of a new output file: ``0o666`` less the process umask."""
    return 0o666 & ~_umask()


def os_error(field: str, path: Path, exc: OSError) -> ConfigError:
    """A one-line error for a failed file-system operation on ``path``."""
    where = "" if field == str(path) else f" {path}"
    return ConfigError(field, f"cannot write{where}: {exc.strerror or exc}")


def _make_dir(path: Path, field: str) -> None:
    if path.exists() and not path.is_dir():
        raise ConfigError(field, f"{path} exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise os_error(field, path, exc) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(field, f"cannot write {path}: permission denied")


def check_output_file(path: str | Path, field: str = "--out") -> Path:
    """Refuse, before any work, an output file that cannot be written; creates its folder."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(field, f"{path} is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise ConfigError(field, f"{path} is not a regular file")
    _make_dir(path.parent if str(path.parent) else Path("."), field)
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(field, f"cannot write {path}: permission denied")
    return path


def check_output_dir(path: str | Path, field: str = "--out") -> Path:
    """Refuse, before any work, an output folder that cannot be created or written."""
    path = Path(path)
    _make_dir(path, field)
    return path


def _real(path: Path) -> Path:
    try:
        return Path(os.path.realpath(path))
    except (OSError, ValueError):
        return Path(os.path.abspath(path))


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file: the same real path, or the same inode (a hard link)."""
    if _real(a) == _real(b):
        return True
    try:
        sa, sb = os.stat(a), os.stat(b)
    except (OSError, ValueError):
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def _inside(path: Path, folder: Path) -> bool:
    return _real(path).is_relative_to(_real(folder))


def check_apart(
    inputs: dict[str, str | Path | None],
    files: dict[str, str | Path | None],
    folders: dict[str, str | Path | None] | None = None,
) -> None:
    """Refuse, before anything is written, an output that is, or would replace, an input.

    Parameters
    ----------
    inputs : dict
        ``{field: path}`` of every file (or folder) the command reads; ``None`` values are skipped.
    files : dict
        ``{field: path}`` of every file the command writes.
    folders : dict, optional
        ``{field: path}`` of every folder the command replaces as a whole (a :class:`StagedDir`).

    Raises
    ------
    ConfigError
        Naming the output option, its path and the input it would destroy: an output file
        that is an input (the same path, a symbolic or a hard link to it, a ``..`` detour),
        an output folder that holds an input or is one, or two outputs that collide.
    """
    ins = [(k, Path(v)) for k, v in inputs.items() if v is not None]
    outs = [(k, Path(v)) for k, v in files.items() if v is not None]
    dirs = [(k, Path(v)) for k, v in (folders or {}).items() if v is not None]
    for field, out in outs:
        for name, src in ins:
            if _same_file(out, src):
                raise ConfigError(field, f"{out} is the input {name} ({src}); refusing to overwrite it")
    for field, out in dirs:
        for name, src in ins:
            if _inside(src, out) or _same_file(out, src):
                raise ConfigError(
                    field,
                    f"{out} holds the input {name} ({src}) and is replaced as a whole; choose another folder",
                )
    written = outs + dirs
    for i, (field, out) in enumerate(written):
        for other, path in written[i + 1 :]:
            if _same_file(out, path):
                raise ConfigError(field, f"{out} is also the output {other}; give them different paths")
    for field, out in outs:
        for other, folder in dirs:
            if _inside(out, folder):
                raise ConfigError(
                    field, f"{out} lies inside the output {other} ({folder}), which is replaced as a whole"
                )


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class StagedDir:
    """Write a folder's files elsewhere, then swap the folder into place in one rename.

    Use as a context manager: write into :attr:`path`; on a clean exit the staging folder
    replaces ``target``; on an exception it is removed and ``target`` is left as it was.

    Parameters
    ----------
    target : Path
        The folder to (re)place. If it exists it must be empty or hold :data:`MARKER`.
    field : str
        Named in errors (``"--out"``).
    """

    def __init__(self, target: str | Path, field: str = "--out") -> None:
        self.target = Path(target)
        self.field = field
        t = self.target
        if t.exists() and not t.is_dir():
            raise ConfigError(field, f"{t} exists and is not a folder")
        if t.is_dir() and any(t.iterdir()) and not (t / MARKER).is_file():
            raise ConfigError(
                field, f"{t} is a non-empty folder that adaptarm did not write; choose a new or empty folder"
            )
        _make_dir(t.parent if str(t.parent) else Path("."), field)
        self.path: Path = Path()

    def _remove_abandoned(self) -> None:
        """Remove the staging folders of this output root that a killed run left behind.

        A staging folder lives only while a run writes its files (seconds), so one of any
        target in the same folder is abandoned when its process no longer exists (SIGKILL)
        or when it is older than :data:`STALE_STAGING_S` (its process ID may have been reused).
        """
        now = time.time()
        for p in self.target.parent.glob(".*.staging-*"):
            if not p.is_dir() or p.is_symlink():
                continue
            pid = p.name.rsplit(".staging-", 1)[1].split("-", 1)[0]
            try:
                age = now - p.stat().st_mtime
            except OSError:
                continue
            if age > STALE_STAGING_S or (
                pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid))
            ):
                shutil.rmtree(p, ignore_errors=True)

    def __enter__(self) -> StagedDir:
        self._remove_abandoned()
        prefix = f".{self.target.name}.staging-{os.getpid()}-"
        try:
            self.path = Path(tempfile.mkdtemp(prefix=prefix, dir=self.target.parent))
        except OSError as exc:
            raise os_error(self.field, self.target.parent, exc) from None
        try:
            os.chmod(self.path, 0o777 & ~_umask())
            (self.path / MARKER).write_text("written by adaptarm; this folder is replaced as a whole\n")
        except OSError as exc:
            shutil.rmtree(self.path, ignore_errors=True)
            raise os_error(self.field, self.target.parent, exc) from None
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            if isinstance(exc, ConfigError) and exc.field.startswith(str(self.path)):
                name = exc.field[len(str(self.path)) :].lstrip("/")
                raise ConfigError(self.field, f"cannot write {self.target} ({name}): {exc.problem}") from None
            return
        old = None
        try:
            if self.target.exists():
                prefix = f".{self.target.name}.staging-{os.getpid()}-old-"
                old = Path(tempfile.mkdtemp(prefix=prefix, dir=self.target.parent))
                os.replace(self.target, old / "x")
            os.replace(self.path, self.target)
        except OSError as e:
            if old is not None and (old / "x").exists() and not self.target.exists():
                os.replace(old / "x", self.target)
            shutil.rmtree(self.path, ignore_errors=True)
            raise os_error(self.field, self.target, e) from None
        finally:
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
