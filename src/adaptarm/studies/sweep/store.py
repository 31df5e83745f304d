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
from adaptarm.output.io import _clean, held_lock

__all__ = [
    "APPLICATION_ID",
    "bind_spec",
    "check_spec",
    "COLUMNS",
    "done_ids",
    "exclusive",
    "open_db",
    "read_rows",
    "flat_metrics",
    "MAGNITUDES",
    "metric_value",
    "run_flags",
    "scalar",
    "summary_names",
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
    busy = f"another sweep is running on {out_dir}; wait for it or use another --out"
    with held_lock(Path(out_dir) / ".sweep.lock", "--out", busy):
        yield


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


def read_rows(db: Path, run_ids=None) -> list[dict[str, Any]]:
    """Every row in the order it was recorded, or those of ``run_ids``: in its order if a list
    (the spec's order), in the recorded order if a set."""
    wanted = None if run_ids is None else set(run_ids)
    con = open_db(Path(db), create=False)
    try:
        cur = con.execute(
            "SELECT run_id, base, params_json, metrics_json, status, error, wall_time_s, code_version FROM runs"
            " ORDER BY rowid"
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
            if wanted is None or a in wanted
        ]
    except (sqlite3.DatabaseError, json.JSONDecodeError) as exc:
        raise _refuse(Path(db), f"unreadable rows ({exc})") from None
    finally:
        con.close()
    if isinstance(run_ids, (list, tuple)):
        rank = {r: i for i, r in enumerate(run_ids)}
        rows.sort(key=lambda r: rank[r["run_id"]])
    return rows


def scalar(v) -> float | None:
    """A metric that is one number (not a flag), as a float; else None."""
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, (int, float)):
        return float(v)
    return None


MAGNITUDES = (
    "max_abs_",
    "rms_",
    "peak_abs_",
    "saturated_samples",
)  # vector metrics whose max means something


def flat_metrics(m: dict[str, Any]) -> dict[str, float]:
    """Every numeric metric as named columns: a number as itself, a list of numbers as one column per
    entry (``NAME_1``, ``NAME_2``, ...) plus ``NAME_max`` for a magnitude per joint (a name that
    starts with one of :data:`MAGNITUDES`: the worst joint).

    Flags (booleans), strings and ``None`` are left out; so is ``wall_time_s`` (a row has its own).
    """
    out: dict[str, float] = {}
    for k, v in m.items():
        if k == "wall_time_s":
            continue
        x = scalar(v)
        if x is not None:
            out[k] = x
        elif isinstance(v, list) and v and all(scalar(e) is not None for e in v):
            out |= {f"{k}_{i + 1}": float(e) for i, e in enumerate(v)}
            if k.startswith(MAGNITUDES):
                out[f"{k}_max"] = float(max(v))
    return out


def metric_value(m: dict[str, Any], name: str) -> float | None:
    """One named column of :func:`flat_metrics` (``None`` when the run has no such value)."""
    return flat_metrics(m).get(name)


def summary_names(metrics: Iterable[str], rows_metrics: Iterable[dict[str, Any]]) -> list[str]:
    """The columns that summarise each metric of a spec: itself if a number, else ``NAME_max`` (magnitudes)
    or ``NAME_1 .. NAME_n``."""
    seen: dict[str, None] = {}
    flats = [flat_metrics(m) for m in rows_metrics]
    for k in metrics:
        cols = {c for f in flats for c in f if c == k or c.startswith(f"{k}_")}
        if k in cols:
            seen[k] = None
        elif f"{k}_max" in cols:
            seen[f"{k}_max"] = None
        else:
            for c in sorted(
                (c for c in cols if c[len(k) + 1 :].isdigit()), key=lambda c: int(c[len(k) + 1 :])
            ):
                seen[c] = None
    return list(seen)


def run_flags(m: dict[str, Any]) -> list[str]:
    """A run's flags (rows written before the status model have only ``torque_limited``)."""
    if "flags" in m:
        return list(m["flags"])
    return ["torque_limited"] if m.get("torque_limited") else []


def _summarised(m: dict[str, Any], metrics: list[str]) -> dict[str, Any]:
    """The entries of ``m`` whose columns (:func:`flat_metrics`: ``K``, ``K_i``, ``K_max``) can be
    named by a summarised metric ``k`` (:func:`summary_names`: ``k`` or a column ``k_...``): the
    same summary as from every entry, without flattening the metrics no one asked for."""
    return {
        key: v
        for key, v in m.items()
        if any(key == k or key.startswith(f"{k}_") or k.startswith(f"{key}_") for k in metrics)
    }


def summarize(
    con: sqlite3.Connection,
    metrics: Iterable[str],
    run_ids: set[str],
    cell_keys: Iterable[str] = (),
    order: list[str] | None = None,
) -> dict[str, Any]:
    """Status and flag counts, and each metric per grid cell, over the rows of ``run_ids`` only.

    A cell is one combination of the ``cell_keys`` (the grid, case and base axes); within a cell
    the runs differ only on the Monte Carlo axes, so a cell of one run gives its value and a cell
    of several gives p5 / p50 / p95 over them. ``order`` (run IDs in spec order) orders the cells.
    """
    status: dict[str, int] = {}
    flags: dict[str, int] = {}
    cells: dict[str, dict[str, Any]] = {}
    first_failure, others = None, 0
    rows = {}
    for rid, st, mj, err, base, pj in con.execute(
        "SELECT run_id, status, metrics_json, error, base, params_json FROM runs ORDER BY run_id"
    ):
        if rid not in run_ids:
            others += 1
            continue
        rows[rid] = (st, json.loads(mj), err, base, json.loads(pj))
    ids = [r for r in (order or []) if r in rows] + sorted(set(rows) - set(order or []))
    metrics = list(metrics)
    wanted = {rid: _summarised(rows[rid][1], metrics) for rid in ids}  # what the columns come from
    names = summary_names(metrics, wanted.values())
    keys = list(cell_keys)
    for rid in ids:
        st, m, err, base, params = rows[rid]
        status[st] = status.get(st, 0) + 1
        for f in run_flags(m):
            flags[f] = flags.get(f, 0) + 1
        if st == "failed" and first_failure is None:
            first_failure = err
        cell = {"base": base} | {k: params.get(k) for k in keys}
        c = cells.setdefault(json.dumps(cell, sort_keys=True), {"cell": cell, "runs": 0, "values": {}})
        c["runs"] += 1
        flat = flat_metrics(wanted[rid])
        for k in names:
            x = flat.get(k)
            if x is not None and np.isfinite(x):
                c["values"].setdefault(k, []).append(x)
    out_cells = [_cell_summary(c) for c in cells.values()]
    return {
        "status": status,
        "flags": flags,
        "cells": out_cells,
        "metrics": names,
        "first_failure": first_failure,
        "other_rows": others,
    }


def _cell_summary(c: dict[str, Any]) -> dict[str, Any]:
    """One cell: its axes, its number of runs, and per metric its value or p5 / p50 / p95 (``n`` values)."""
    stats = {}
    for k, v in c["values"].items():
        if len(v) == 1:
            stats[k] = {"value": v[0], "n": 1}
        else:
            stats[k] = {f"p{q}": float(np.percentile(v, q)) for q in (5, 50, 95)} | {"n": len(v)}
    return {"cell": c["cell"], "runs": c["runs"], "metrics": stats}
