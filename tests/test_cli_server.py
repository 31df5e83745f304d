"""``adaptarm serve``: a forwarded command behaves as the same command run in a fresh process.

Each test starts its own server in a private socket folder (``ADAPTARM_SERVER_DIR``), so a
developer's server is never used. Speed is the ``cli`` row of ``adaptarm bench``, not a test.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from adaptarm.studies.user_costs import SCENARIO_TOML
from adaptarm.tools import client, server

pytestmark = pytest.mark.skipif(not client.supported(), reason="needs fork and Unix sockets")

SCENARIO = SCENARIO_TOML  # puma560, computed torque: {duration_s} and {backend} to fill

# Prints whether the CLI process itself imported NumPy: a forwarded command never does.
CLIENT = (
    "import sys; from adaptarm import cli; code = cli.main(); "
    "print('client imported numpy:', 'numpy' in sys.modules, file=sys.stderr); sys.exit(code)"
)


def _env(sock: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "ADAPTARM_NO_SERVER"}
    return {**env, "ADAPTARM_SERVER_DIR": str(sock), **extra}


def _cli(env, *args, cwd, client=False, **kw) -> subprocess.CompletedProcess:
    head = [sys.executable, "-c", CLIENT] if client else [sys.executable, "-m", "adaptarm.cli"]
    return subprocess.run([*head, *args], env=env, cwd=cwd, capture_output=True, text=True, **kw)


@pytest.fixture
def served(tmp_path):
    """(env, server pid): a detached server in tmp_path/sock, stopped afterwards."""
    env = _env(tmp_path / "sock")
    res = _cli(env, "serve", "--detach", "--idle-timeout-s", "300", cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stderr
    pid = int(res.stdout.split("(pid ")[1].split(")")[0])
    yield env, pid
    stop = _cli(env, "serve", "--stop", cwd=tmp_path, timeout=60)
    assert _gone(pid), (
        stop.stdout,
        stop.stderr,
        _proc_state(pid),
        [p.read_text() for p in (tmp_path / "sock").glob("*.log")],
    )


def _gone(pid: int, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                return True  # exited, not yet reaped by its new parent
        except (OSError, IndexError):
            return True
        time.sleep(0.05)
    return False


def _proc_state(pid: int) -> str:
    try:
        status = Path(f"/proc/{pid}/status").read_text().splitlines()[:3]
        return f"{status} wchan {Path(f'/proc/{pid}/wchan').read_text()} children {_descendants(pid)}"
    except OSError as exc:
        return str(exc)


def _descendants(pid: int) -> set[int]:
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - out
        out |= frontier
    return out


def _without_wall(text: str) -> str:
    return "\n".join(line.split(" (wall")[0] for line in text.splitlines())


def test_a_forwarded_run_writes_the_same_files_and_says_the_same(served, tmp_path):
    env, _ = served
    (tmp_path / "s.toml").write_text(SCENARIO.format(duration_s=0.5, backend="auto"))
    here = _cli({**env, "ADAPTARM_NO_SERVER": "1"}, "run", "s.toml", "--out", "a", cwd=tmp_path, client=True)
    there = _cli(env, "run", "s.toml", "--out", "b", cwd=tmp_path, client=True)
    assert "client imported numpy: True" in here.stderr
    assert "client imported numpy: False" in there.stderr, there.stderr  # it was forwarded
    assert here.returncode == there.returncode == 0
    assert _without_wall(here.stdout).replace("a/", "b/") == _without_wall(there.stdout)
    assert here.stderr == there.stderr.replace("False", "True")
    for name in ("timeseries.csv", "scenario.json", "response.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    ma, mb = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in "ab")
    timing = lambda m: {k: v for k, v in m.items() if k != "wall_time_s" and not k.endswith("_us")}  # noqa: E731
    assert timing(ma) == timing(mb)
    modes = {d: sorted((p.name, p.stat().st_mode) for p in (tmp_path / d).iterdir()) for d in "ab"}
    assert modes["a"] == modes["b"]  # the client's umask was applied


def test_errors_usage_and_help_keep_their_exit_codes_and_one_line(served, tmp_path):
    env, _ = served
    for args, code in (
        (["run", "missing.toml"], 2),
        (["bogus"], 2),
        (["--help"], 0),
        (["serve", "--status"], 0),
    ):
        here = _cli({**env, "ADAPTARM_NO_SERVER": "1"}, *args, cwd=tmp_path)
        there = _cli(env, *args, cwd=tmp_path)
        assert here.returncode == there.returncode == code, (args, there.stderr)
        assert here.stderr == there.stderr and "Traceback" not in there.stderr
        assert here.stdout == there.stdout or args[0] == "serve"


def test_stdin_and_the_working_folder_are_the_clients(served, tmp_path):
    env, _ = served
    sub = tmp_path / "deeper"
    sub.mkdir()
    (sub / "s.toml").write_text(SCENARIO.format(duration_s=0.05, backend="auto"))
    res = _cli(env, "run", "s.toml", "--out", "r", "--no-plot", cwd=sub, client=True, input="ignored\n")
    assert res.returncode == 0, res.stderr
    assert "client imported numpy: False" in res.stderr
    assert (sub / "r" / "timeseries.csv").is_file()


def test_ctrl_c_reaches_the_command_and_a_killed_client_stops_it(served, tmp_path):
    env, pid = served
    (tmp_path / "long.toml").write_text(SCENARIO.format(duration_s=600.0, backend="python"))
    args = [sys.executable, "-m", "adaptarm.cli", "run", "long.toml", "--out", "r", "--no-plot"]
    for sig, code in ((signal.SIGINT, 130), (signal.SIGKILL, -9)):
        standby = _settled(pid, 2)  # the standby and its worker, which will run the command
        proc = subprocess.Popen(args, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        assert len(_settled(pid, 4)) == 4  # running it, with the next standby pair ready
        time.sleep(0.3)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == code, err
        if sig == signal.SIGINT:
            assert b"interrupted; completed outputs were kept" in err
        deadline = time.monotonic() + 30
        while _descendants(pid) & standby and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _descendants(pid) & standby  # the command did not outlive its client
        assert not (tmp_path / "r").exists()


def _settled(pid: int, count: int, timeout_s: float = 30.0) -> set[int]:
    """The server's descendants once there are ``count`` of them."""
    deadline = time.monotonic() + timeout_s
    while len(found := _descendants(pid)) != count and time.monotonic() < deadline:
        time.sleep(0.02)
    return found


def test_a_changed_adaptarm_stops_the_server_and_the_command_runs_here(tmp_path):
    mark = tmp_path / "version"
    mark.write_text("1")
    script = (
        "import sys; from adaptarm.tools import server; fp = server.fingerprint; "
        f"server.fingerprint = lambda: fp() + open({str(mark)!r}).read(); "
        "from adaptarm import cli; sys.exit(cli.main(['serve', '--idle-timeout-s', '300']))"
    )
    env = _env(tmp_path / "sock")
    srv = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert "serving on" in srv.stdout.readline()
        res = _cli(env, "robots", "--path", "ur5", cwd=tmp_path, client=True)
        assert res.returncode == 0 and "client imported numpy: False" in res.stderr
        mark.write_text("2")  # as if a file of adaptarm had been edited
        res = _cli(env, "robots", "--path", "ur5", cwd=tmp_path, client=True)
        assert res.returncode == 0 and "client imported numpy: True" in res.stderr  # ran here
        assert srv.wait(timeout=30) == 0
        assert not client.socket_path().exists() or os.environ.get("ADAPTARM_SERVER_DIR")
        assert not list((tmp_path / "sock").glob("*.sock"))
    finally:
        srv.kill()
        srv.wait()


def test_interpreter_options_or_an_import_time_variable_run_the_command_here(served, tmp_path):
    env, _ = served
    res = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", CLIENT, "robots", "--path", "ur5"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0 and "client imported numpy: True" in res.stderr
    res = _cli({**env, "MPLBACKEND": "svg"}, "robots", "--path", "ur5", cwd=tmp_path, client=True)
    assert res.returncode == 0 and "client imported numpy: True" in res.stderr
    res = _cli({**env, "ADAPTARM_OTHER": "x"}, "robots", "--path", "ur5", cwd=tmp_path, client=True)
    assert "client imported numpy: False" in res.stderr  # not read at import time: forwarded


def _raw(env) -> socket.socket:
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    conn.settimeout(10)
    conn.connect(str(Path(env["ADAPTARM_SERVER_DIR"]) / client.socket_path().name))
    return conn


def test_hostile_requests_are_refused_and_the_server_serves_on(served, tmp_path):
    env, _ = served
    silent = _raw(env)  # connects and never speaks: must block nobody
    for payload in (
        b"not json\n",
        b"[1, 2]\n",
        b'{"argv": "run"}\n',
        b"{" + b"x" * (2 << 20),
        b'{"argv": []}\n',
    ):
        with _raw(env) as conn:
            try:
                conn.sendall(payload)
                reply = conn.recv(4096)
            except (BrokenPipeError, ConnectionResetError):  # the 2 MiB one: cut off at 1 MiB
                reply = b"refused"
            assert b"refused" in reply, (payload[:20], reply)
    res = _cli(env, "robots", "--path", "ur5", cwd=tmp_path, client=True)
    assert res.returncode == 0 and "client imported numpy: False" in res.stderr
    silent.close()


def test_an_open_socket_folder_is_refused_in_one_line(tmp_path):
    sock = tmp_path / "sock"
    sock.mkdir(mode=0o755)
    sock.chmod(0o755)
    res = _cli(_env(sock), "serve", "--idle-timeout-s", "5", cwd=tmp_path, timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "mode 0700" in res.stderr, res.stderr
    res = _cli(_env(sock), "serve", "--idle-timeout-s", "nan", cwd=tmp_path, timeout=60)
    assert res.returncode == 2 and "idle-timeout-s" in res.stderr


def test_a_second_server_is_refused_and_an_idle_one_exits(served, tmp_path):
    env, _ = served
    res = _cli(env, "serve", cwd=tmp_path, timeout=60)
    assert res.returncode == 2 and "already runs" in res.stderr and res.stderr.count("\n") == 1
    other = _env(tmp_path / "idle")
    t0 = time.monotonic()
    res = _cli(other, "serve", "--idle-timeout-s", "0.5", cwd=tmp_path, timeout=60)
    assert res.returncode == 0 and "serving on" in res.stdout
    assert time.monotonic() - t0 < 30
    assert not list((tmp_path / "idle").glob("*.sock"))


def test_two_servers_started_at_once_give_one_server(tmp_path, monkeypatch):
    # Both used to find no server to ping; the second one's unlink took the first one's socket.
    import fcntl

    env = _env(tmp_path / "sock")
    args = [sys.executable, "-m", "adaptarm.cli", "serve", "--idle-timeout-s", "3"]
    procs = [
        subprocess.Popen(
            args, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], outs
    loser = next(err for p, (_, err) in zip(procs, outs, strict=True) if p.returncode == 2)
    assert "already runs" in loser and loser.count("\n") == 1, loser
    # the lock alone refuses a server, before any socket is touched
    monkeypatch.setenv("ADAPTARM_SERVER_DIR", str(tmp_path / "sock"))
    sock = client.socket_path()
    with open(f"{sock}.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        res = _cli(env, "serve", "--idle-timeout-s", "3", cwd=tmp_path, timeout=60)
    assert res.returncode == 2 and "already runs or starts" in res.stderr and res.stderr.count("\n") == 1
    assert not sock.exists()


def test_the_checks_of_a_request():
    state = {
        "interpreter": client._interpreter(),  # noqa: SLF001
        "env": server.import_time_env(dict(os.environ)),
        "fingerprint": server.fingerprint(),
    }
    good = client._request(["robots"])  # noqa: SLF001
    assert server._check(good, state) is None  # noqa: SLF001
    assert server._check({**good, "argv": ["a", 1]}, state) == "argv must be a list of strings"  # noqa: SLF001
    assert "import time" in server._check({**good, "env": {**good["env"], "PYTHONPATH": "/x"}}, state)  # noqa: SLF001
    assert server._check({**good, "interpreter": "other"}, state) == "interpreter options differ"  # noqa: SLF001
    assert server._check(good, {**state, "fingerprint": "old"}) == "stale"  # noqa: SLF001


def test_the_fingerprint_sees_an_edited_file(tmp_path, monkeypatch):
    (tmp_path / "a.py").write_text("x = 1\n")
    monkeypatch.setattr(server, "_package_dir", lambda: tmp_path)
    before = server.fingerprint()
    assert server.fingerprint() == before
    (tmp_path / "a.py").write_text("x = 22\n")
    assert server.fingerprint() != before


def test_a_killed_server_leaves_no_standby_behind(tmp_path):
    env = _env(tmp_path / "sock")
    res = _cli(env, "serve", "--detach", "--idle-timeout-s", "300", cwd=tmp_path, timeout=120)
    pid = int(res.stdout.split("(pid ")[1].split(")")[0])
    standby = _settled(pid, 2)
    assert len(standby) == 2
    os.kill(pid, signal.SIGKILL)
    assert all(_gone(p) for p in standby)
    res = _cli(env, "robots", "--path", "ur5", cwd=tmp_path, client=True)  # a dead socket: run here
    assert res.returncode == 0 and "client imported numpy: True" in res.stderr


def test_a_crashing_command_prints_its_traceback(tmp_path):
    script = (
        "import sys; from adaptarm.tools import server\n"
        "def crash(argv): raise RuntimeError('boom in ' + argv[0])\n"
        "server.serve(crash, idle_timeout_s=120, announce=lambda line: print(line, flush=True))\n"
    )
    env = _env(tmp_path / "sock")
    srv = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert "serving on" in srv.stdout.readline()
        res = _cli(env, "robots", cwd=tmp_path, client=True)
        assert res.returncode == 1 and "client imported numpy: False" in res.stderr
        assert "Traceback" in res.stderr and "RuntimeError: boom in robots" in res.stderr
    finally:
        srv.terminate()
        srv.wait(timeout=30)


def test_a_nice_or_nohup_client_keeps_its_process_rules(served, tmp_path):
    env, pid = served
    res = subprocess.run(
        ["nice", "-n", "5", sys.executable, "-c", CLIENT, "robots", "--path", "ur5"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0 and "client imported numpy: True" in res.stderr  # not forwarded
    (tmp_path / "long.toml").write_text(SCENARIO.format(duration_s=600.0, backend="python"))
    args = [sys.executable, "-m", "adaptarm.cli", "run", "long.toml", "--out", "r", "--no-plot"]

    def ignore_hangup():
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    _settled(pid, 2)
    proc = subprocess.Popen(args, env=env, cwd=tmp_path, stderr=subprocess.PIPE, preexec_fn=ignore_hangup)
    assert len(_settled(pid, 4)) == 4
    proc.send_signal(signal.SIGHUP)  # as after `nohup`: the command goes on
    time.sleep(1.0)
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
