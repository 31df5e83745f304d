"""A seeded campaign of bad and mutated inputs (``docs/reliability.md`` is generated from it).

Each tried input must either run (and then give finite results, or stop as ``diverged``
with a message) or be refused with a one-line :class:`~adaptarm.base.errors.ConfigError`. Any
other exception is a bug; :func:`run_campaign` counts outcomes per category.
"""

from __future__ import annotations

import copy
import random
import tomllib
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.output.paths import scenario_dir
from adaptarm.scenario import build, scenarios

CATEGORIES = (
    "delete a key",
    "wrong type",
    "out-of-range number",
    "unknown key",
    "bad TOML text",
    "bad choice",
    "wrong-length vector",
    "huge gain",
    "native binding",
)
# Mutations of the native core's binding arguments (support.native_attacks), run in a child process.
BINDING_CATEGORY = "native binding"


def _mutate(raw: dict[str, Any], rng: random.Random, category: str) -> dict[str, Any] | str:
    raw = copy.deepcopy(raw)
    sections = [k for k, v in raw.items() if isinstance(v, dict) and v]
    sec = rng.choice(sections)
    key = rng.choice(sorted(raw[sec]))
    if category == "delete a key":
        del raw[sec][key]
    elif category == "wrong type":
        raw[sec][key] = rng.choice(["text", True, [1, "a"], {"x": 1}, 3])
    elif category == "out-of-range number":
        raw[sec][key] = rng.choice([-1.0, -1e9, 0.0, 1e300, float("nan"), float("inf")])
    elif category == "unknown key":
        raw[sec][key + rng.choice(["_", "s", "x"])] = raw[sec].pop(key)
    elif category == "bad choice":
        raw[sec][key] = rng.choice(["puma9000", "kalman", "position_only", "", "STEP"])
    elif category == "wrong-length vector":
        raw[sec][key] = [0.1] * rng.choice([0, 1, 2, 4, 7])
    elif category == "huge gain":
        raw.setdefault("controller", {})[rng.choice(["kp_per_s2", "F", "M", "kd_per_s", "K1"])] = rng.choice(
            [1e9, 1e6, -5.0, 0.0]
        )
    elif category == "bad TOML text":
        return rng.choice(
            [
                "[robot\nname = 1",
                "x = = 2",
                "[payload]\nmass_kg = 1\nmass_kg = 2\n",
                "\x00\x01",
                "a.b.c = [1,",
            ]
        )
    return raw


def run_campaign(n_per_category: int = 25, seed: int = 2026, duration_s: float = 0.05) -> dict[str, Counter]:
    """Mutate every shipped scenario ``n_per_category`` times per category; count outcomes.

    The ``native binding`` category mutates the arguments of the native core's bindings instead
    (:func:`support.native_attacks.random_attack`, seeded with ``seed``) and runs them in a child
    process, so that a crash is counted, not fatal.

    Outcomes: ``"refused"`` (ConfigError), ``"ran"`` (finite results), ``"diverged"`` (stopped
    with a message), ``"traceback"`` (any other exception: a bug), ``"nan"`` (a finished run
    with non-finite numbers: a bug).
    """
    rng = random.Random(seed)
    files = sorted(p for p in scenario_dir().glob("*.toml"))
    bases = {p: tomllib.loads(p.read_text()) for p in files}
    counts: dict[str, Counter] = {c: Counter() for c in CATEGORIES}
    for category in CATEGORIES:
        if category == BINDING_CATEGORY:
            counts[category] = _binding_counts(n_per_category, seed)
            continue
        for i in range(n_per_category):
            path = files[i % len(files)]
            mutated = _mutate(bases[path], rng, category)
            counts[category][_outcome(mutated, path, duration_s)] += 1
    return counts


def _binding_counts(n: int, seed: int) -> Counter:
    """One argument of one binding mutated (size, kind, non-finite, huge, negative), then the C++
    loop run: refused (ValueError), ran, diverged, nan, or traceback (any other exception or a crash)."""
    from adaptarm.sim import native

    if not native.available():
        return Counter()
    from support.native_attacks import run_binding_campaign

    return run_binding_campaign(n, seed)


def _outcome(mutated, path: Path, duration_s: float) -> str:
    try:
        if isinstance(mutated, str):
            try:
                raw = tomllib.loads(mutated)
            except tomllib.TOMLDecodeError as exc:
                raise ConfigError("scenario", f"invalid TOML: {exc}") from None
        else:
            raw = mutated
        sc = scenarios.from_dict(raw, source=str(path))
        sc = sc.with_overrides({"simulation.duration_s": duration_s, "simulation.pre_roll_s": 0.0})
        res = build.run(sc)
    except ConfigError as exc:
        return "refused" if "\n" not in str(exc) else "traceback"
    except Exception:  # noqa: BLE001 - counted as a bug
        return "traceback"
    if res.status == "diverged":
        return "diverged" if res.message else "traceback"
    arrays = [res.q, res.qd, res.tau, *res.signals.values()]
    return "ran" if all(np.all(np.isfinite(a)) for a in arrays) else "nan"


def counts_markdown(counts: dict[str, Counter]) -> str:
    cols = ("refused", "ran", "diverged", "traceback", "nan")
    lines = ["| category | tried | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for cat, c in counts.items():
        lines.append(f"| {cat} | {sum(c.values())} | " + " | ".join(str(c.get(k, 0)) for k in cols) + " |")
    total = Counter()
    for c in counts.values():
        total.update(c)
    lines.append(
        f"| **all** | {sum(total.values())} | " + " | ".join(str(total.get(k, 0)) for k in cols) + " |"
    )
    return "\n".join(lines)


BEGIN, END = "<!-- campaign table: begin -->", "<!-- campaign table: end -->"


def update_doc(path: str | Path, n_per_category: int = 100) -> str:
    """Rewrite the campaign table between the markers of ``docs/reliability.md``; returns it."""
    path = Path(path)
    text = path.read_text()
    table = counts_markdown(run_campaign(n_per_category))
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    path.write_text(text[:a] + "\n" + table + "\n" + text[b:])
    return table
