"""A resident ``adaptarm`` process: a CLI command without the start-up cost of a fresh one.

A fresh ``adaptarm`` process spends about 0.3 s on the interpreter and the NumPy and Pinocchio
imports before it does any work (docs/performance.md), six times the 5 s simulation it may be
asked for. ``adaptarm serve`` keeps one process whose imports are done. While it runs, each
``adaptarm`` command (the console script or ``python -m adaptarm.cli``) hands the server its
arguments, working folder, environment, umask and its three standard streams (the file
descriptors themselves, passed over a Unix socket), and the server forks a child that runs the
command as the fresh process would have: same streams, so output, pipes, terminals and progress
bars behave as before, same files, same exit status. The client forwards Ctrl-C, SIGTERM and
SIGHUP to the child, and the child is stopped if the client dies.

The server keeps a *standby* forked in advance, blocked in ``accept``, with its own
pre-forked *worker* beside it: no fork lies between a connection and its command. The standby
reads the request, checks it, passes it with the descriptors to its worker, and reports the
worker's exit status to the client; meanwhile the server forks the next standby. A client
that connects and stays silent holds one standby, never the server.

A command runs in this process as before (nothing is forwarded) when:

- no server runs for this Python and this copy of adaptarm (the socket's name is a hash of
  both), or ``ADAPTARM_NO_SERVER`` is set, or the platform lacks ``fork`` or Unix sockets;
- the client was started with interpreter options (``-X importtime``, ``-W``, ``-O``, ...) or
  with a different value of an environment variable that is read at import time
  (:data:`IMPORT_TIME_ENV`: ``PYTHON*``, ``LD_*``, locale, matplotlib's, ``HOME``, ``TZ``);
- adaptarm's files changed since the server started (any ``.py`` of the package or the native
  extension), or a package was installed, upgraded or removed (the site-packages folder's
  modification time): the server then also exits, so it never runs old code.

Safety: the socket lives in a folder that must be owned by the user with mode 0700 (it is
refused otherwise, on both sides), the socket itself is 0600, and the standby checks the
peer's user id (``SO_PEERCRED``). A request is JSON of at most :data:`MAX_REQUEST_BYTES`; a
malformed one is answered with a refusal and cannot stop the server. An idle server exits
after ``idle_timeout_s``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import struct
import sys
import time
from typing import TYPE_CHECKING

from adaptarm.base.errors import ConfigError
from adaptarm.tools.client import (
    _SIGNALS,
    _interpreter,
    _Lines,
    _package_dir,
    _private_dir,
    _send,
    ping,
    process_limits,
    socket_path,
    supported,
)

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path
    from typing import Any

__all__ = ["IMPORT_TIME_ENV", "fingerprint", "import_time_env", "prepare_environment", "serve"]

IMPORT_TIME_ENV = ("PYTHON", "LD_", "LC_", "LANG", "MPL", "HOME", "XDG_CONFIG_HOME", "XDG_CACHE_HOME", "TZ")
KILL_AFTER_S = 5.0  # after the client died and SIGTERM was sent
# The server sets these to 1 before NumPy loads (as the CLI limits BLAS threads to 1 anyway), so
# that it forks with a single thread; a client's value still reaches the command's subprocesses.
_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
# The signals a client relays; blocked in a standby once it holds a client, and in a worker
# until its command starts.
_HELD = frozenset(getattr(signal, name) for name in _SIGNALS)


def fingerprint() -> str:
    """A hash of every adaptarm source file, the native extension and site-packages (path, size, mtime)."""
    import hashlib
    import importlib.util

    files = sorted(
        os.path.join(root, name)
        for root, _dirs, names in os.walk(_package_dir())
        for name in names
        if name.endswith(".py")
    )
    spec = importlib.util.find_spec("adaptarm_native")
    if spec is not None and spec.origin:
        files.append(spec.origin)
    files += _site_dirs()  # an installed, upgraded or removed package changes its folder's mtime
    h = hashlib.sha256()
    for f in files:
        with contextlib.suppress(OSError):
            st = os.stat(f)
            h.update(f"{f}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _site_dirs() -> list[str]:
    import site

    dirs = [*getattr(site, "getsitepackages", list)(), getattr(site, "USER_SITE", None) or ""]
    return [d for d in dirs if d and os.path.isdir(d)]


def import_time_env(env: dict[str, str]) -> dict[str, str]:
    """The variables of ``env`` read at import time, which must match the server's."""
    return {k: v for k, v in env.items() if k.startswith(IMPORT_TIME_ENV) and k not in _THREAD_ENV}


# --- the server ---------------------------------------------------------------------------


def prepare_environment() -> None:
    """Before NumPy loads: one BLAS thread, so that the server forks a single-threaded process."""
    for key in _THREAD_ENV:
        os.environ[key] = "1"  # the CLI limits BLAS to one thread in any case


def serve(
    handler: Callable[[list[str]], int],
    *,
    warm: Callable[[], None] | None = None,
    started_fingerprint: str | None = None,
    idle_timeout_s: float = 3600.0,
    announce: Callable[[str], None] | None = None,
) -> None:
    """Accept commands on :func:`socket_path` until SIGTERM, SIGINT or ``idle_timeout_s`` idle.

    Parameters
    ----------
    handler : callable
        Runs one command's argument list in the worker and returns its exit status
        (:func:`adaptarm.cli.main`).
    idle_timeout_s : float
        The server exits after this long without a connection.
    started_fingerprint : str, optional
        :func:`fingerprint` taken before the server's imports (default: now), so that a file
        edited while the server warms up makes it stale.
    warm : callable, optional
        Run by each pre-forked worker before it waits for its command (a short command, say):
        the first command of a fresh fork is slower by what it touches first, and this moves
        that cost off the command's path. Its errors are ignored.
    announce : callable, optional
        Called with a one-line description once the socket listens.
    """
    if not supported():
        raise ConfigError("serve", "this platform has no fork or Unix sockets; run commands directly")
    if not idle_timeout_s > 0:
        raise ConfigError("serve", f"--idle-timeout-s must be > 0, got {idle_timeout_s!r}")
    path = socket_path()
    _private_dir(path.parent, create=True)
    with _server_lock(path) as lock:  # held while this server lives: a second one cannot slip in
        if ping() is not None:
            raise ConfigError("serve", f"a server already runs on {path} (adaptarm serve --stop ends it)")
        with contextlib.suppress(FileNotFoundError):
            path.unlink()  # a socket left by a server that was killed
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        listener.bind(str(path))
        os.chmod(path, 0o600)
        listener.listen(64)
        inode = path.stat().st_ino
        state = {
            "server_pid": os.getpid(),
            "lock_fd": lock,
            "socket": str(path),
            "started": time.time(),
            "fingerprint": started_fingerprint or fingerprint(),
        }
        state["interpreter"], state["env"] = _interpreter(), import_time_env(dict(os.environ))
        if announce:
            announce(f"adaptarm: serving on {path} (pid {os.getpid()}); adaptarm serve --stop ends it")
        try:
            _accept_loop(listener, (handler, warm), state, idle_timeout_s)
        finally:
            listener.close()
            with contextlib.suppress(OSError):
                if path.stat().st_ino == inode:
                    path.unlink()


def _server_lock(path: Path):
    """An exclusive lock on ``<socket>.lock`` (:func:`~adaptarm.output.io.held_lock`; its descriptor).

    Two servers started in the same instant both found no server to ping, and the second
    one's unlink took the first one's socket away; the lock makes the check and the bind one
    step. The server's forks close it (:func:`_fork_standby`): a command still running when its
    server stops does not keep a new server from starting.
    """
    from adaptarm.output.io import held_lock

    busy = f"a server already runs or starts on {path} (adaptarm serve --stop ends it)"
    return held_lock(path.with_name(path.name + ".lock"), "serve", busy, mode=0o600)


def _accept_loop(listener: socket.socket, job: tuple, state: dict, idle_timeout_s: float) -> None:
    """Keep one standby ready until SIGTERM or SIGINT, or until ``idle_timeout_s`` pass idle.

    The server never accepts itself: a pre-forked *standby* blocks in ``accept`` with its own
    pre-forked worker beside it, so that no fork lies between a client's connection and its
    command. The standby writes a byte on a pipe when it takes a connection, and the server
    forks the next one. The signal handlers only set a flag: an exception raised from a
    handler can land in an at-fork hook (logging has one), where Python ignores it.
    """
    import selectors

    stop: list[int] = []
    wake_r, wake_w = os.pipe()
    taken_r, taken_w = os.pipe()
    for fd in (wake_r, wake_w, taken_r):
        os.set_blocking(fd, False)
    previous = signal.set_wakeup_fd(wake_w)
    for name in ("SIGTERM", "SIGINT"):
        signal.signal(getattr(signal, name), lambda signum, frame: stop.append(signum))
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # standbys are reaped by the kernel
    listener.setblocking(True)  # for the standbys' accept (the flag is shared with them)
    sel = selectors.DefaultSelector()
    for fd in (wake_r, taken_r):
        sel.register(fd, selectors.EVENT_READ)
    spawn = lambda: _fork_standby(listener, taken_w, (sel, wake_r, wake_w, taken_r), job, state)  # noqa: E731
    standby, last = spawn(), time.monotonic()
    try:
        while not stop and time.monotonic() - last < idle_timeout_s:
            sel.select(min(1.0, idle_timeout_s))
            with contextlib.suppress(OSError):
                os.read(wake_r, 512)
            taken = b""
            with contextlib.suppress(OSError):
                taken = os.read(taken_r, 512)
            if taken:
                last = time.monotonic()
            if not stop and (taken or not _alive(standby)):
                standby = spawn()
    finally:
        with contextlib.suppress(OSError):
            os.kill(standby, signal.SIGTERM)
        signal.set_wakeup_fd(previous)
        sel.close()
        for fd in (wake_r, wake_w, taken_r, taken_w):
            os.close(fd)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _parent_death_signal(sig: int) -> None:
    """Linux: the signal this process gets when the server dies (0: none); elsewhere nothing."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, int(sig))  # PR_SET_PDEATHSIG


def _fork_standby(listener: socket.socket, taken_w: int, server_fds: tuple, job: tuple, state: dict) -> int:
    """Fork a standby (and, in it, its worker); the standby's pid."""
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        for name in ("SIGTERM", "SIGINT", "SIGCHLD"):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
        sel, *fds = server_fds
        sel.close()
        for fd in (*fds, state["lock_fd"]):
            os.close(fd)
        _parent_death_signal(signal.SIGTERM)  # a waiting standby must not outlive the server
        if os.getppid() != state["server_pid"]:
            os._exit(0)
        code = _standby(listener, taken_w, job, state)
    except BaseException:  # noqa: BLE001 - a standby must never return into the server's loop
        code = 1
    finally:
        os._exit(code)


def _standby(listener: socket.socket, taken_w: int, job: tuple, state: dict) -> int:
    """Take one connection and serve it with the worker forked beforehand."""
    mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    worker = os.fork()
    if worker == 0:
        listener.close()
        os.close(taken_w)
        mine.close()
        _waiting_worker(theirs, *job)  # never returns
    theirs.close()
    try:
        conn, _ = listener.accept()
    except OSError:  # out of descriptors, say: let the server fork the next standby a second later
        time.sleep(1.0)
        return 1
    # From here on this is a client's session: the server's SIGTERM (stop, stale code, idle)
    # must not cut it between handing the command over and reporting its pid, and it outlives
    # the server, in a session of its own (a Ctrl-C or Ctrl-Z meant for a foreground server
    # does not reach it).
    signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    os.write(taken_w, b"x")  # the server forks the next standby
    listener.close()
    os.close(taken_w)
    with contextlib.suppress(OSError):
        os.setsid()
    _parent_death_signal(0)
    try:
        with conn, mine:
            return _serve_one(conn, state, mine, worker)
    finally:
        with contextlib.suppress(ChildProcessError):
            os.waitpid(worker, 0)  # a worker not used exits on the closed channel


def _waiting_worker(
    channel: socket.socket, handler: Callable[[list[str]], int], warm: Callable[[], None] | None
) -> None:
    """The pre-forked worker: warm up, wait for the request its standby accepts, then run it.

    Its signals are blocked until the command starts (:func:`_worker` unblocks them), so that
    one relayed meanwhile is not spent on the warm-up's own handlers: it reaches the command.
    """
    signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    if warm is not None:
        with contextlib.suppress(Exception):
            warm()
    try:
        lines = _Lines(channel)
        request = lines.read(with_fds=True)
    except BaseException:  # noqa: BLE001 - the standby is gone or sent nothing usable
        request = None
    if request is None or len(lines.fds) != 3:
        os._exit(0)
    _worker(channel, lines.fds, request, handler)  # never returns


def _check(request: dict[str, Any], state: dict) -> str | None:
    """Why ``request`` cannot run here, or ``None``."""
    argv, env = request.get("argv"), request.get("env")
    if not (isinstance(argv, list) and all(isinstance(a, str) for a in argv)):
        return "argv must be a list of strings"
    if not (isinstance(env, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in env.items())):
        return "env must map strings to strings"
    if not isinstance(request.get("cwd"), str) or not isinstance(request.get("umask"), int):
        return "cwd must be a string and umask an integer"
    if request.get("interpreter") != state["interpreter"]:
        return "interpreter options differ"
    if import_time_env(env) != state["env"]:
        return "environment differs in a variable read at import time"
    if request.get("limits") != process_limits():
        return "process limits differ (nice, CPU affinity, rlimits or cgroup)"
    if fingerprint() != state["fingerprint"]:
        return "stale"
    return None


def _serve_one(conn: socket.socket, state: dict, channel: socket.socket, worker: int) -> int:
    """Read and check one request; hand it to ``worker`` over ``channel``; report its exit status."""
    conn.settimeout(10.0)
    if hasattr(socket, "SO_PEERCRED"):
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        if struct.unpack("3i", creds)[1] != os.getuid():
            return 1
    lines = _Lines(conn)
    try:
        request = lines.read(with_fds=True)
    except (OSError, ValueError) as exc:
        _send(conn, {"refused": f"malformed request: {exc}"})
        return 1
    if request is None:
        return 0
    if request.get("ping"):
        _send(conn, {k: v for k, v in state.items() if k not in ("env", "interpreter")})
        return 0
    why = _check(request, state) if len(lines.fds) == 3 else "three file descriptors expected"
    if why is not None:
        _send(conn, {"refused": why})
        if why == "stale":  # adaptarm changed on disk: this server must not run old code
            with contextlib.suppress(OSError):
                os.kill(state["server_pid"], signal.SIGTERM)
        return 0
    _send(conn, {"pid": worker})
    try:  # the client confirms it still waits (it runs the command itself if the pid came late)
        go = lines.read()
    except (OSError, ValueError):
        go = None
    if not (go and go.get("go") is True):
        return 0
    conn.settimeout(None)
    _send(channel, request, lines.fds)
    for fd in lines.fds:
        os.close(fd)
    status = _wait(conn, lines, worker)
    if os.WIFSIGNALED(status):
        _send(conn, {"killed_by": os.WTERMSIG(status)})
    else:
        _send(conn, {"exit": os.waitstatus_to_exitcode(status)})
    return 0


def _wait(conn: socket.socket, lines: _Lines, pid: int) -> int:
    """The worker's wait status.

    Relays the client's signals; if the client dies, the worker gets SIGTERM and, after
    :data:`KILL_AFTER_S` (the native loop does not look at signals), SIGKILL.
    """
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(conn, selectors.EVENT_READ)
    pidfd = None
    with contextlib.suppress(AttributeError, OSError):  # no pidfd before Linux 5.3 or in a sandbox
        pidfd = os.pidfd_open(pid)
        sel.register(pidfd, selectors.EVENT_READ)
    kill_at = None
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return status
        if kill_at is not None and time.monotonic() >= kill_at:
            os.kill(pid, signal.SIGKILL)
            kill_at = None
        timeout = (
            0.05 if pidfd is None else (None if kill_at is None else max(0.0, kill_at - time.monotonic()))
        )
        for key, _ in sel.select(timeout):
            if key.fileobj is conn and _relay(lines, pid):
                sel.unregister(conn)
                os.kill(pid, signal.SIGTERM)  # the client is gone: so is the command
                kill_at = time.monotonic() + KILL_AFTER_S


def _relay(lines: _Lines, pid: int) -> bool:
    """Relay every signal the client has sent; whether the client has gone."""
    while True:
        try:
            msg = lines.read()
        except (OSError, ValueError):
            return True
        if msg is None:
            return True
        if isinstance(msg.get("signal"), int) and msg["signal"] in _HELD:
            os.kill(pid, msg["signal"])
        if b"\n" not in lines.buf:
            return False


def _worker(
    conn: socket.socket, fds: list[int], request: dict[str, Any], handler: Callable[[list[str]], int]
) -> None:
    """In the worker: become the client's process (streams, folder, environment) and run."""
    code = 1
    try:
        conn.close()
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        _reopen_stdio()
        with contextlib.suppress(OSError):
            os.setsid()  # no job-control stop (SIGTTOU) on writing to the client's terminal
        ignored = {int(n) for n in request.get("ignored", []) if isinstance(n, int)}
        for name in ("SIGINT", "SIGHUP", "SIGTERM"):
            sig = getattr(signal, name)
            default = signal.default_int_handler if name == "SIGINT" else signal.SIG_DFL
            signal.signal(sig, signal.SIG_IGN if int(sig) in ignored else default)  # as nohup left them
        os.umask(request["umask"])
        os.environ.clear()
        os.environ.update(request["env"])
        import tempfile

        tempfile.tempdir = None  # the client's TMPDIR
        sys.argv = [request.get("argv0") or "adaptarm", *request["argv"]]
        if sys.path and sys.path[0] == os.getcwd():  # python -m put the server's folder first
            sys.path[0] = request["cwd"]
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)
        try:
            os.chdir(request["cwd"])
        except OSError as exc:
            print(f"adaptarm: error: the working folder {request['cwd']}: {exc.strerror}", file=sys.stderr)
            code = 2
        else:
            code = _run(handler, request["argv"])
    finally:
        _exit(code)


def _run(handler: Callable[[list[str]], int], argv: list[str]) -> int:
    try:
        return int(handler(argv) or 0)
    except SystemExit as exc:  # argparse's --help and usage errors
        if exc.code is None or isinstance(exc.code, int):
            return int(exc.code or 0)
        print(exc.code, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        sys.excepthook(*sys.exc_info())
        return 130
    except BaseException:  # noqa: BLE001 - a bug: the traceback a fresh process would print
        sys.excepthook(*sys.exc_info())
        return 1


def _reopen_stdio() -> None:
    """New ``sys.std*`` objects on the received descriptors, buffered as a fresh process's are."""
    import io

    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        old = getattr(sys, name)
        raw = io.FileIO(fd, "r" if fd == 0 else "w", closefd=False)
        tty = raw.isatty()
        buffered = io.BufferedReader(raw) if fd == 0 else io.BufferedWriter(raw)
        stream = io.TextIOWrapper(
            buffered,
            encoding=getattr(old, "encoding", None) or "utf-8",
            errors=getattr(old, "errors", None) or "strict",
            newline="\n",
            line_buffering=fd == 2 or (fd == 1 and tty),
            write_through=fd == 2 or bool(getattr(old, "write_through", False)),  # -u, PYTHONUNBUFFERED
        )
        setattr(sys, name, stream)
        setattr(sys, f"__{name}__", stream)


def _exit(code: int) -> None:
    import atexit
    import threading

    with contextlib.suppress(BaseException):
        threading._shutdown()  # noqa: SLF001 - join the command's threads, as interpreter exit does
    with contextlib.suppress(BaseException):
        atexit._run_exitfuncs()  # noqa: SLF001 - a forked worker ends with os._exit
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(BaseException):
            stream.flush()
    os._exit(code)
