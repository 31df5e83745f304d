"""The client side of ``adaptarm serve``: hand a command to the running server, or say it cannot.

:func:`forward` is all the console script imports before it knows whether a server takes the
command, so this module imports only the standard library's small pieces. The mechanism, its
rules and its safety are described in :mod:`adaptarm.tools.server`.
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

from adaptarm.base.errors import ConfigError

TYPE_CHECKING = False  # typing itself is not imported: it would cost the client 3 ms
if TYPE_CHECKING:
    from typing import Any

__all__ = [
    "MAX_REQUEST_BYTES",
    "PID_TIMEOUT_S",
    "forward",
    "ping",
    "process_limits",
    "socket_path",
    "start_detached",
    "stop",
    "supported",
]

MAX_REQUEST_BYTES = 1 << 20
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


def _interpreter() -> str:
    unbuffered = getattr(sys.stdout, "write_through", None)  # python -u
    return repr((sys.flags, sys.warnoptions, sys._xoptions, sys.executable, sys.version, unbuffered))  # noqa: SLF001 - -X options


# --- framing: one JSON object per line, the first request line with the client's fds ---------


def _send(conn: socket.socket, obj: dict[str, Any], fds: list[int] | None = None) -> None:
    data = json.dumps(obj).encode() + b"\n"
    if fds:
        anc = [(socket.SOL_SOCKET, socket.SCM_RIGHTS, struct.pack(f"{len(fds)}i", *fds))]
        sent = conn.sendmsg([data], anc)
        data = data[sent:]
    if data:  # a send of nothing to a peer that has already closed would be EPIPE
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
        try:
            obj = json.loads(line)
        except RecursionError:
            raise ValueError("a request nested too deeply") from None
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


def _ignored() -> list[int]:
    """The relayed signals this process ignores (``nohup``, a script's background job)."""
    return [int(sig) for name in _SIGNALS if signal.getsignal(sig := getattr(signal, name)) is signal.SIG_IGN]


def process_limits() -> list:
    """What the kernel limits a process by: nice, CPU affinity, resource limits and cgroup.

    A command forked by the server has the server's; it runs in its caller's process instead
    when they differ (``nice``, ``taskset``, ``ulimit``, a batch job's cgroup).
    """
    import resource

    names = ("RLIMIT_CPU", "RLIMIT_AS", "RLIMIT_DATA", "RLIMIT_FSIZE", "RLIMIT_NOFILE", "RLIMIT_STACK")
    limits: list = [os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, "getpriority") else None]
    limits.append(sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None)
    limits += [list(resource.getrlimit(getattr(resource, n))) for n in names if hasattr(resource, n)]
    try:
        with open("/proc/self/cgroup") as f:
            limits.append(f.read())
    except OSError:
        limits.append(None)
    return limits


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
        "ignored": _ignored(),
        "limits": process_limits(),
    }


PID_TIMEOUT_S = 10.0  # a server that does not answer within this (stopped, say): run here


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
    with conn, _Relay(conn, request["ignored"]) as relay:
        try:
            conn.settimeout(PID_TIMEOUT_S)
            _send(conn, request, [0, 1, 2])
            lines = _Lines(conn)
            reply = lines.read()
            if not reply or "pid" not in reply:
                return None  # refused (stale server, other environment) or gone: run here
            conn.settimeout(None)
            _send(conn, {"go": True})  # only now does the worker start
        except (OSError, ValueError):
            return None
        relay.start()
        code = _follow(lines)
    if code < 0:  # killed by a signal: so is this process, as a parent expects
        signal.signal(-code, signal.SIG_DFL)
        os.kill(os.getpid(), -code)
        return 128 - code
    return code


class _Relay:
    """Forwards SIGINT, SIGTERM and SIGHUP (those not ignored) to the worker once it runs.

    Installed before the request is sent, so that an early Ctrl-C is held, not a traceback.
    """

    def __init__(self, conn: socket.socket, ignored: list[int]) -> None:
        self.conn, self.ignored, self.held, self.live, self.previous = conn, set(ignored), [], False, {}

    def __enter__(self) -> _Relay:
        for name in _SIGNALS:
            sig = getattr(signal, name)
            if int(sig) not in self.ignored:
                self.previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, frame) -> None:
        if not self.live:
            self.held.append(signum)
            return
        with contextlib.suppress(OSError):
            _send(self.conn, {"signal": signum})

    def start(self) -> None:
        self.live = True
        for signum in self.held:
            self._on_signal(signum, None)

    def __exit__(self, *exc) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        if not self.live and self.held:  # not handed over: the signal is this process's own
            signal.raise_signal(self.held[0])


def _follow(lines: _Lines) -> int:
    """The worker's exit status (minus the signal that killed it)."""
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
            return -int(reply["killed_by"])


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
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out, start_new_session=True, cwd=folder
        )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (info := ping()) is not None:
            return info
        if proc.poll() is not None:
            tail = log.read_text(errors="replace").strip().splitlines()[-1:] or ["no output"]
            raise ConfigError("serve", f"the server did not start: {tail[0]} (log {log})")
        time.sleep(0.02)
    raise ConfigError("serve", f"the server did not answer within {timeout_s:g} s (log {log})")
