"""A sweep's result table: one SQLite file, opened through one path that refuses what it did not write.

``results.sqlite`` is stamped with :data:`APPLICATION_ID`; a file that is not SQLite, is
corrupt, or holds other tables is refused with a one-line error instead of a traceback (or,
worse, being written into). Rows are written in one transaction per batch. A run whose
status is ``failed`` (it raised) does not count as done: the next invocation runs it again
unless told not to, and its new row replaces the failed one. Summaries count only the rows
of the current spec's run IDs.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import sqlite3
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.output.io import _clean

__all__ = [
    "APPLICATION_ID",
    "bind_spec",
    "check_spec",
    "COLUMNS",
    "done_ids",
    "exclusive",
    "open_db",
    "read_rows",
    "scalar",
    "SCHEMA",
    "summarize",
    "sweep_names",
    "write_rows",
]

APPLICATION_ID = 0x41444152  # "ADAR"
COLUMNS = (
    "run_id",
    "sweep",
    "base",
    "params_json",
    "metrics_json",
    "status",
    "error",
    "wall_time_s",
    "code_version",
    "finished_at",
)
SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    sweep TEXT NOT NULL,
    base TEXT NOT NULL,
    params_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    status TEXT NOT NULL,
    error TEXT,
    wall_time_s REAL,
    code_version TEXT NOT NULL,
    finished_at TEXT NOT NULL
);
"""
_SQLITE_MAGIC = b"SQLite format 3\x00"


def _refuse(path: Path, problem: str) -> ConfigError:
    return ConfigError(
        str(path), f"{problem}; it is not an adaptarm results database (move it away or use another --out)"
    )


def _check_existing(con: sqlite3.Connection, path: Path) -> None:
    app_id = con.execute("PRAGMA application_id").fetchone()[0]
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if app_id not in (0, APPLICATION_ID):
        raise _refuse(path, f"SQLite application id {app_id:#x}")
    if not tables and app_id == 0:
        return  # an empty database: ours to set up
    if tables not in ({"runs"}, {"runs", "spec"}):
        raise _refuse(path, f"holds the tables {', '.join(sorted(tables))}")
    cols = tuple(r[1] for r in con.execute("PRAGMA table_info(runs)"))
    if cols != COLUMNS:
        raise _refuse(path, "its runs table has other columns")


def open_db(path: Path, *, create: bool = True) -> sqlite3.Connection:
    """Open (or, with ``create``, create) a results database; anything foreign is refused."""
    path = Path(path)
    if path.exists():
        if not path.is_file():
            raise _refuse(path, "not a regular file")
        try:
            with path.open("rb") as f:
                head = f.read(len(_SQLITE_MAGIC))
        except OSError as exc:
            raise ConfigError(str(path), f"cannot read: {exc.strerror or exc}") from None
        if head and head != _SQLITE_MAGIC:
            raise _refuse(path, "not an SQLite file")
    elif not create:
        raise ConfigError(str(path), "no results database here; run the sweep first")
    else:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(str(path.parent), f"cannot create: {exc.strerror or exc}") from None
    con = None
    try:
        con = sqlite3.connect(path, timeout=30)
        _check_existing(con, path)
        if create:
            con.execute("PRAGMA journal_mode=WAL")
            con.executescript(SCHEMA)
            con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            con.commit()
    except (sqlite3.DatabaseError, ConfigError) as exc:
        if con is not None:
            con.close()
        if isinstance(exc, ConfigError):
            raise
        raise _refuse(path, f"SQLite says {exc}") from None
    return con


SPEC_SCHEMA = "CREATE TABLE IF NOT EXISTS spec (key TEXT PRIMARY KEY, value TEXT NOT NULL);"


def _spec_hash(name: str, spec_file: Path) -> tuple[str, str]:
    real = os.path.realpath(spec_file)
    return hashlib.sha256(json.dumps([name, real]).encode()).hexdigest()[:16], real


def _check_bound(con: sqlite3.Connection, path: Path, name: str, spec_file: Path) -> bool:
    """Raise if the database belongs to another spec; whether it is bound at all."""
    digest, real = _spec_hash(name, spec_file)
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    bound = dict(con.execute("SELECT key, value FROM spec").fetchall()) if "spec" in tables else {}
    if bound and bound.get("hash") != digest:
        raise ConfigError(
            "--out",
            f"{path} belongs to the sweep {bound.get('name')!r} of {bound.get('file')}; "
            f"give sweep {name!r} of {real} another --out",
        )
    if not bound and "runs" in tables:
        names = {r[0] for r in con.execute("SELECT DISTINCT sweep FROM runs")} - {name}
        if names:
            raise ConfigError(
                "--out",
                f"{path} holds the results of the sweep {sorted(names)[0]!r}; give sweep {name!r} another --out",
            )
    return bool(bound)


def check_spec(path: Path, name: str, spec_file: Path) -> None:
    """Before anything is written: refuse a ``results.sqlite`` bound to another spec (read-only)."""
    path = Path(path)
    if not path.is_file():
        return
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=30)
    except sqlite3.Error:
        return  # open_db refuses it with its reason
    try:
        _check_bound(con, path, name, spec_file)
    except sqlite3.Error:
        pass  # not ours or damaged: open_db says why
    finally:
        con.close()


def sweep_names(db: Path) -> list[str]:
    """The distinct sweep names of a results database's rows (read-only)."""
    con = open_db(Path(db), create=False)
    try:
        return sorted(r[0] for r in con.execute("SELECT DISTINCT sweep FROM runs"))
    finally:
        con.close()


def bind_spec(con: sqlite3.Connection, path: Path, name: str, spec_file: Path) -> None:
    """Bind the database to one sweep spec (its name and file), or refuse another spec's sweep.

    The spec hash is the SHA-256 of the sweep's name and the real path of its file, so an
    edited spec (a grid point more, an edited base) still resumes in its folder while another
    sweep file is refused before a row is written (:func:`check_spec` checks it read-only
    before the database is even opened for writing). A database of an older adaptarm is
    bound on first use unless it holds rows of another sweep name.
    """
    if _check_bound(con, path, name, spec_file):
        return
    digest, real = _spec_hash(name, spec_file)
    with con:
        con.execute(SPEC_SCHEMA)
        con.executemany("INSERT INTO spec VALUES (?, ?)", [("hash", digest), ("name", name), ("file", real)])


@contextlib.contextmanager
def exclusive(out_dir: Path) -> Iterator[None]:
    """Hold ``out_dir/.sweep.lock`` so that two sweeps never work on one folder at once."""
    lock = Path(out_dir) / ".sweep.lock"
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise ConfigError("--out", f"cannot write {lock}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(
                "--out", f"another sweep is running on {out_dir}; wait for it or use another --out"
            ) from None
        yield
    finally:
        os.close(fd)


def done_ids(con: sqlite3.Connection, *, retry_failed: bool = True) -> set[str]:
    """Run IDs already in the table (without the failed ones when ``retry_failed``)."""
    query = "SELECT run_id FROM runs" + (" WHERE status != 'failed'" if retry_failed else "")
    return {r[0] for r in con.execute(query)}


def write_rows(con: sqlite3.Connection, sweep: str, rows: Iterable[dict], version: str) -> int:
    """Insert rows in one transaction; a finished run is never counted twice, a failed one is replaced."""
    now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    n = 0
    with con:
        for r in rows:
            cur = con.execute(
                "INSERT INTO runs VALUES (?,?,?,?,?,?,?,?,?,?) ON CONFLICT(run_id) DO UPDATE SET "
                "sweep = excluded.sweep, base = excluded.base, params_json = excluded.params_json, "
                "metrics_json = excluded.metrics_json, status = excluded.status, error = excluded.error, "
                "wall_time_s = excluded.wall_time_s, code_version = excluded.code_version, "
                "finished_at = excluded.finished_at WHERE runs.status = 'failed'",
                (
                    r["run_id"],
                    sweep,
                    r["base"],
                    json.dumps(_clean(r["params"]), sort_keys=True),
                    json.dumps(_clean(r["metrics"]), sort_keys=True),
                    r["status"],
                    r["error"],
                    r["wall_time_s"],
                    version,
                    now,
                ),
            )
            n += cur.rowcount
    return n


def read_rows(db: Path, run_ids: set[str] | None = None) -> list[dict[str, Any]]:
    """Every row (or those of ``run_ids``), ordered by run ID."""
    con = open_db(Path(db), create=False)
    try:
        cur = con.execute(
            "SELECT run_id, base, params_json, metrics_json, status, error, wall_time_s, code_version FROM runs"
            " ORDER BY run_id"
        )
        rows = [
            {
                "run_id": a,
                "base": b,
                "params": json.loads(c),
                "metrics": json.loads(d),
                "status": e,
                "error": f,
                "wall_time_s": g,
                "code_version": h,
            }
            for a, b, c, d, e, f, g, h in cur
            if run_ids is None or a in run_ids
        ]
    except (sqlite3.DatabaseError, json.JSONDecodeError) as exc:
        raise _refuse(Path(db), f"unreadable rows ({exc})") from None
    finally:
        con.close()
    return rows


def scalar(v) -> float | None:
    """A metric as one number: itself, or the largest magnitude of a list; else None."""
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return float(max(abs(x) for x in v))
    return None


def summarize(con: sqlite3.Connection, metrics: Iterable[str], run_ids: set[str]) -> dict[str, Any]:
    """Status counts and p5/p50/p95 of each metric over the rows of ``run_ids`` only."""
    status: dict[str, int] = {}
    values: dict[str, list[float]] = {m: [] for m in metrics}
    first_failure = None
    others = 0
    for rid, st, mj, err in con.execute(
        "SELECT run_id, status, metrics_json, error FROM runs ORDER BY run_id"
    ):
        if rid not in run_ids:
            others += 1
            continue
        status[st] = status.get(st, 0) + 1
        if st == "failed" and first_failure is None:
            first_failure = err
        m = json.loads(mj)
        for k in values:
            x = scalar(m.get(k))
            if x is not None and np.isfinite(x):
                values[k].append(x)
    pct = {
        k: ({f"p{q}": float(np.percentile(v, q)) for q in (5, 50, 95)} | {"n": len(v)} if v else {"n": 0})
        for k, v in values.items()
    }
    return {"status": status, "percentiles": pct, "first_failure": first_failure, "other_rows": others}
