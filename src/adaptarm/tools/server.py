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

The forking server has three levels: the server accepts and forks at once (it never reads a
request, so a client that connects and stays silent blocks nothing); the fork, the *session*,
reads the request, checks it, forks the *worker* that runs the command, and reports the
worker's exit status to the client.

A command runs in this process as before (nothing is forwarded) when:

- no server runs for this Python and this copy of adaptarm (the socket's name is a hash of
  both), or ``ADAPTARM_NO_SERVER`` is set, or the platform lacks ``fork`` or Unix sockets;
- the client was started with interpreter options (``-X importtime``, ``-W``, ``-O``, ...) or
  with a different value of an environment variable that is read at import time
  (:data:`IMPORT_TIME_ENV`: ``PYTHON*``, ``LD_*``, locale, matplotlib's, ``HOME``, ``TZ``);
- adaptarm's files changed since the server started (any ``.py`` of the package or the native
  extension): the server then also exits, so it never runs old code.

Safety: the socket lives in a folder that must be owned by the user with mode 0700 (it is
refused otherwise, on both sides), the socket itself is 0600, and the session checks the
peer's user id (``SO_PEERCRED``). A request is JSON of at most :data:`MAX_REQUEST_BYTES`; a
malformed one is answered with a refusal and cannot stop the server. An idle server exits
after ``idle_timeout_s``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import struct
import sys
import time
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

from adaptarm.base.errors import ConfigError

if TYPE_CHECKING:  # the client imports as little as it can
    from collections.abc import Callable
    from typing import Any

__all__ = [
    "IMPORT_TIME_ENV",
    "MAX_REQUEST_BYTES",
    "fingerprint",
    "forward",
    "import_time_env",
    "ping",
    "serve",
    "socket_path",
    "start_detached",
    "stop",
    "supported",
]

MAX_REQUEST_BYTES = 1 << 20
IMPORT_TIME_ENV = ("PYTHON", "LD_", "LC_", "LANG", "MPL", "HOME", "XDG_CONFIG_HOME", "XDG_CACHE_HOME", "TZ")
# The server sets these to 1 before NumPy loads (as the CLI limits BLAS threads to 1 anyway), so
# that it forks with a single thread; a client's value still reaches the command's subprocesses.
_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def supported() -> bool:
    """Whether this platform can serve and forward (``fork``, Unix sockets, fd passing)."""
    return hasattr(os, "fork") and hasattr(socket, "AF_UNIX") and hasattr(socket, "SCM_RIGHTS")


def _socket_dir() -> Path:
    if os.environ.get("ADAPTARM_SERVER_DIR"):
        return Path(os.environ["ADAPTARM_SERVER_DIR"])
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and Path(runtime).is_dir():
        return Path(runtime) / "adaptarm"
    return Path("/tmp") / f"adaptarm-{os.getuid()}"


def _package_dir() -> Path:
    return Path(__file__).resolve().parents[1]


def socket_path() -> Path:
    """The server's socket for this Python and this copy of adaptarm.

    In ``$ADAPTARM_SERVER_DIR``, else ``$XDG_RUNTIME_DIR/adaptarm``, else ``/tmp/adaptarm-UID``.
    """
    key = f"{os.path.realpath(sys.executable)}\0{_package_dir()}\0{sys.version}".encode()
    return _socket_dir() / f"server-{zlib.crc32(key):08x}{zlib.adler32(key):08x}.sock"


def _private_dir(folder: Path, *, create: bool) -> bool:
    """Whether ``folder`` is a directory of this user's that nobody else can enter.

    With ``create`` it is made (mode 0700) if missing, and a folder that fails the test is
    refused with a :class:`ConfigError` instead of ``False``.
    """
    if create:
        with contextlib.suppress(FileExistsError):
            folder.mkdir(mode=0o700, parents=True)
    try:
        st = folder.lstat()
    except OSError:
        return False
    import stat

    ok = stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o077
    if not ok and create:
        raise ConfigError(
            "serve", f"{folder}: the socket folder must be a directory owned by you with mode 0700"
        )
    return ok


def fingerprint() -> str:
    """A hash of every adaptarm source file and the native extension (path, size, mtime)."""
    import hashlib
    import importlib.util

    h = hashlib.sha256()
    files = sorted(_package_dir().rglob("*.py"))
    spec = importlib.util.find_spec("adaptarm_native")
    if spec is not None and spec.origin:
        files.append(Path(spec.origin))
    for f in files:
        with contextlib.suppress(OSError):
            st = f.stat()
            h.update(f"{f}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def import_time_env(env: dict[str, str]) -> dict[str, str]:
    """The variables of ``env`` read at import time, which must match the server's."""
    return {k: v for k, v in env.items() if k.startswith(IMPORT_TIME_ENV) and k not in _THREAD_ENV}


def _interpreter() -> str:
    return repr((sys.flags, sys.warnoptions, sys._xoptions, sys.executable, sys.version))  # noqa: SLF001 - -X options


# --- framing: one JSON object per line, the first request line with the client's fds ---------


def _send(conn: socket.socket, obj: dict[str, Any], fds: list[int] | None = None) -> None:
    data = json.dumps(obj).encode() + b"\n"
    if fds:
        anc = [(socket.SOL_SOCKET, socket.SCM_RIGHTS, struct.pack(f"{len(fds)}i", *fds))]
        sent = conn.sendmsg([data], anc)
        data = data[sent:]
    conn.sendall(data)


class _Lines:
    """Reads newline-framed JSON from a socket, keeping the fds of the first message."""

    def __init__(self, conn: socket.socket) -> None:
        self.conn, self.buf, self.fds = conn, b"", []

    def read(self, *, with_fds: bool = False) -> dict[str, Any] | None:
        while b"\n" not in self.buf:
            if len(self.buf) > MAX_REQUEST_BYTES:
                raise ValueError("request too long")
            if with_fds:
                chunk, anc, _flags, _addr = self.conn.recvmsg(65536, socket.CMSG_SPACE(16))
                for level, kind, payload in anc:
                    if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
                        n = len(payload) // 4
                        self.fds += list(struct.unpack(f"{n}i", payload[: 4 * n]))
            else:
                chunk = self.conn.recv(65536)
            if not chunk:
                return None
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        obj = json.loads(line)
        if not isinstance(obj, dict):
            raise ValueError("a request is a JSON object")
        return obj


# --- the client ---------------------------------------------------------------------------


def _connect(timeout_s: float | None = None) -> socket.socket | None:
    path = socket_path()
    if not supported() or not path.exists() or not _private_dir(path.parent, create=False):
        return None
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    conn.settimeout(timeout_s)
    try:
        conn.connect(str(path))
    except OSError:
        conn.close()
        return None
    return conn


def _request(argv: list[str]) -> dict[str, Any]:
    umask = os.umask(0)
    os.umask(umask)
    return {
        "argv": argv,
        "argv0": sys.argv[0] if sys.argv else "adaptarm",
        "cwd": os.getcwd(),
        "env": dict(os.environ),
        "umask": umask,
        "interpreter": _interpreter(),
    }


def forward(argv: list[str]) -> int | None:
    """Run ``argv`` in the server, if one can take it; its exit status, or ``None`` to run here."""
    if os.environ.get("ADAPTARM_NO_SERVER") or not supported():
        return None
    try:
        for fd in (0, 1, 2):
            os.fstat(fd)
        request = _request(argv)
    except OSError:  # a closed standard stream or a deleted working folder: run here
        return None
    conn = _connect()
    if conn is None:
        return None
    with conn:
        try:
            _send(conn, request, [0, 1, 2])
            lines = _Lines(conn)
            reply = lines.read()
        except (OSError, ValueError):
            return None
        if not reply or "pid" not in reply:
            return None  # refused (stale server, other environment) or gone: run here
        return _follow(conn, lines)


def _follow(conn: socket.socket, lines: _Lines) -> int:
    """Wait for the worker's exit status, relaying this process's signals to it."""

    def relay(signum, frame):
        with contextlib.suppress(OSError):
            _send(conn, {"signal": signum})

    previous = {}
    for name in _SIGNALS:
        sig = getattr(signal, name)
        previous[sig] = signal.signal(sig, relay)
    try:
        while True:
            try:
                reply = lines.read()
            except InterruptedError:  # pragma: no cover - PEP 475 retries recv itself
                continue
            except (OSError, ValueError):
                reply = None
            if reply is None:
                print("adaptarm: error: the server ended the command without an exit status", file=sys.stderr)
                return 1
            if "exit" in reply:
                return int(reply["exit"])
            if "killed_by" in reply:
                return 128 + int(reply["killed_by"])
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def ping(timeout_s: float = 2.0) -> dict[str, Any] | None:
    """The running server's description (pid, socket, start time), or ``None``."""
    conn = _connect(timeout_s)
    if conn is None:
        return None
    with conn:
        try:
            _send(conn, {"ping": True})
            return _Lines(conn).read()
        except (OSError, ValueError):
            return None


def stop(timeout_s: float = 10.0) -> int | None:
    """Stop the running server; its pid, or ``None`` if none ran."""
    info = ping()
    if not info or "server_pid" not in info:
        return None
    pid = int(info["server_pid"])
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while socket_path().exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    return pid


def start_detached(*, idle_timeout_s: float, timeout_s: float = 60.0) -> dict[str, Any]:
    """Start ``adaptarm serve`` in the background; the server's description once it answers."""
    import subprocess

    if (info := ping()) is not None:
        return info
    folder = socket_path().parent
    _private_dir(folder, create=True)
    log = socket_path().with_suffix(".log")
    cmd = [sys.executable, "-m", "adaptarm.cli", "serve", "--idle-timeout-s", repr(idle_timeout_s)]
    with open(log, "ab") as out:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out, start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (info := ping()) is not None:
            return info
        if proc.poll() is not None:
            tail = log.read_text(errors="replace").strip().splitlines()[-1:] or ["no output"]
            raise ConfigError("serve", f"the server did not start: {tail[0]} (log {log})")
        time.sleep(0.02)
    raise ConfigError("serve", f"the server did not answer within {timeout_s:g} s (log {log})")


# --- the server ---------------------------------------------------------------------------


def prepare_environment() -> None:
    """Before NumPy loads: one BLAS thread, so that the server forks a single-threaded process."""
    for key in _THREAD_ENV:
        os.environ.setdefault(key, "1")


def serve(
    handler: Callable[[list[str]], int],
    *,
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
    announce : callable, optional
        Called with a one-line description once the socket listens.
    """
    if not supported():
        raise ConfigError("serve", "this platform has no fork or Unix sockets; run commands directly")
    if not idle_timeout_s > 0:
        raise ConfigError("serve", f"--idle-timeout-s must be > 0, got {idle_timeout_s!r}")
    path = socket_path()
    _private_dir(path.parent, create=True)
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
        "socket": str(path),
        "started": time.time(),
        "fingerprint": fingerprint(),
    }
    state["interpreter"], state["env"] = _interpreter(), import_time_env(dict(os.environ))
    if announce:
        announce(f"adaptarm: serving on {path} (pid {os.getpid()}); adaptarm serve --stop ends it")
    try:
        _accept_loop(listener, handler, state, idle_timeout_s)
    finally:
        listener.close()
        with contextlib.suppress(OSError):
            if path.stat().st_ino == inode:
                path.unlink()


def _accept_loop(
    listener: socket.socket, handler: Callable[[list[str]], int], state: dict, idle_timeout_s: float
) -> None:
    """Accept and fork until SIGTERM or SIGINT (which only set a flag) or ``idle_timeout_s`` idle.

    The handlers raise nothing: an exception raised from a signal handler can land in an
    at-fork hook (logging has one), where Python ignores it and the server would run on.
    The signal's wake-up byte (:func:`signal.set_wakeup_fd`) ends the wait instead.
    """
    import selectors

    stop: list[int] = []
    wake_r, wake_w = os.pipe()
    for fd in (wake_r, wake_w):
        os.set_blocking(fd, False)
    previous = signal.set_wakeup_fd(wake_w)
    for name in ("SIGTERM", "SIGINT"):
        signal.signal(getattr(signal, name), lambda signum, frame: stop.append(signum))
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # sessions are reaped by the kernel
    listener.setblocking(False)
    sel = selectors.DefaultSelector()
    sel.register(listener, selectors.EVENT_READ)
    sel.register(wake_r, selectors.EVENT_READ)
    try:
        while not stop:
            if not sel.select(idle_timeout_s):
                return  # idle
            with contextlib.suppress(OSError):
                os.read(wake_r, 512)
            try:
                conn, _ = listener.accept()
            except (BlockingIOError, InterruptedError):
                continue
            _fork_session(conn, (listener, sel, wake_r, wake_w), handler, state)
    finally:
        signal.set_wakeup_fd(previous)
        sel.close()
        os.close(wake_r)
        os.close(wake_w)


def _fork_session(
    conn: socket.socket, server_fds: tuple, handler: Callable[[list[str]], int], state: dict
) -> None:
    conn.setblocking(True)
    try:
        pid = os.fork()
    except OSError:
        conn.close()
        return
    if pid == 0:
        signal.set_wakeup_fd(-1)
        listener, sel, wake_r, wake_w = server_fds
        listener.close()
        sel.close()
        os.close(wake_r)
        os.close(wake_w)
        _session(conn, handler, state)  # never returns
    conn.close()


def _session(conn: socket.socket, handler: Callable[[list[str]], int], state: dict) -> None:
    """In the fork: read and check one request, run it in a worker, report its exit status."""
    code = 0
    try:
        for name in ("SIGTERM", "SIGINT", "SIGCHLD"):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
        code = _serve_one(conn, handler, state)
    except BaseException:  # noqa: BLE001 - a session must never return into the accept loop
        code = 1
    finally:
        os._exit(code)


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
    if fingerprint() != state["fingerprint"]:
        return "stale"
    return None


def _serve_one(conn: socket.socket, handler: Callable[[list[str]], int], state: dict) -> int:
    conn.settimeout(10.0)
    uid = os.getuid()
    if hasattr(socket, "SO_PEERCRED"):
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        if struct.unpack("3i", creds)[1] != uid:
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
            os.kill(state["server_pid"], signal.SIGTERM)
        return 0
    conn.settimeout(None)
    pid = os.fork()
    if pid == 0:
        _worker(conn, lines.fds, request, handler)  # never returns
    for fd in lines.fds:
        os.close(fd)
    _send(conn, {"pid": pid})
    status, usage = _wait(conn, lines, pid)
    cpu_s = usage.ru_utime + usage.ru_stime
    if os.WIFSIGNALED(status):
        _send(conn, {"killed_by": os.WTERMSIG(status), "worker_cpu_s": cpu_s})
    else:
        _send(conn, {"exit": os.waitstatus_to_exitcode(status), "worker_cpu_s": cpu_s})
    return 0


def _wait(conn: socket.socket, lines: _Lines, pid: int) -> tuple[int, Any]:
    """The worker's wait status and resource usage; relays the client's signals, stops the worker if the client dies."""
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(conn, selectors.EVENT_READ)
    pidfd = os.pidfd_open(pid) if hasattr(os, "pidfd_open") else None
    if pidfd is not None:
        sel.register(pidfd, selectors.EVENT_READ)
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            return status, usage
        for key, _ in sel.select(None if pidfd is not None else 0.05):
            if key.fileobj is not conn:
                continue
            try:
                msg = lines.read()
            except (OSError, ValueError):
                msg = None
            if msg is None:  # the client is gone: so is the command
                sel.unregister(conn)
                os.kill(pid, signal.SIGTERM)
            elif isinstance(msg.get("signal"), int) and msg["signal"] in _relayed():
                os.kill(pid, msg["signal"])


def _relayed() -> set[int]:
    return {int(getattr(signal, name)) for name in _SIGNALS}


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
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
        os.umask(request["umask"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = [request.get("argv0") or "adaptarm", *request["argv"]]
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
            line_buffering=fd == 2 or (fd == 1 and tty),
            write_through=fd == 2,
        )
        setattr(sys, name, stream)
        setattr(sys, f"__{name}__", stream)


def _exit(code: int) -> None:
    import atexit

    with contextlib.suppress(BaseException):
        atexit._run_exitfuncs()  # noqa: SLF001 - a forked worker ends with os._exit
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(BaseException):
            stream.flush()
    os._exit(code)
