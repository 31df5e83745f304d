"""Kim & Shin from rest with the borrowed limits ("(a)"): gain sensitivity, stability map, gain search (slow).

    .venv/bin/python benchmarks/kim_shin_gains.py sensitivity   # ~5 min: table for the docs
    .venv/bin/python benchmarks/kim_shin_gains.py map           # ~1 min: the stability map
    .venv/bin/python benchmarks/kim_shin_gains.py search        # ~15 min: the gain search log
    .venv/bin/python benchmarks/kim_shin_gains.py recheck       # the earlier search's stable sets again
    .venv/bin/python benchmarks/kim_shin_gains.py docs          # rewrite the generated docs blocks

"(a)" in the outputs is ``kim_shin1983.STABILITY_VARIANT`` (``puma560_limits``): no pre-roll, torque
clipped at the PUMA 560's borrowed limits (not the paper's setup, which pre-rolls and has no limit),
T = 1 ms for the ratios; "(c)" is ``from_rest`` (no pre-roll, no limit). Outputs go to benchmarks/output/; ``docs`` copies
them into the marked blocks of docs/kim_shin1983.md.

**The gain search.** Unknowns F, M, F', M' (G = N = 1; only the products matter).
Objective: the worst ratio ours/paper over the 18 cells of Tables II and III under (a) at
T = 1 ms, *subject to* stability (no divergence, every error <= 10 deg) at T = 1, 2 and 5 ms
with all three loads and both commands. Candidates that break the constraint are infeasible,
whatever their ratio.
Candidates are ranked lexicographically: first by the number of unstable (command, load, T)
cases (0 = feasible; 18 cases), then by the worst ratio. So the search first looks for a
stable set and then minimises the worst ratio among stable ones.
Stopping rule: (1) every point of the grid F = M in {250, 500, 1000, 2000, 4000, 8000} x
F' = M' in {0, 3, 10, 30}; (2) from the best grid point by that ranking, a compass search over
the four gains separately (each multiplied and divided by a step, starting at 2; a zero gain
tries 1 instead), moving to the first neighbour that ranks better and halving the step in log
space (x2, x2^(1/2), x2^(1/4)) when none does; stop when the step falls below 2^(1/4) or after
40 evaluations in stage 2.
A gain set "wins every cell" if it is feasible and its worst ratio is <= 1.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

from adaptarm.studies.experiments import kim_shin1983 as ks

OUT = Path(__file__).resolve().parent / "output"
DOC = Path(__file__).resolve().parents[1] / "docs" / "kim_shin1983.md"
SCALES = (0.1, 0.3, 1.0, 3.0)
KEYS = ("controller.F", "controller.M", "controller.F_prime", "controller.M_prime")


def _fmt_stable(st: dict) -> list[str]:
    return ["yes" if st[t] else "**no**" for t in (1.0, 2.0, 5.0)]


def sensitivity() -> str:
    lines = [
        "| scale on F, F', M, M' | worst ratio (a) | cells lost (a) | worst ratio (c) | peak torque (c) j1, j2, j3 [N m] | stable T = 1 ms | 2 ms | 5 ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in SCALES:
        r = ks.evaluate_gains(ks.scaled_gains(s), with_unlimited=True)
        pk = ", ".join(f"{x:.0f}" for x in r["peak_torque_unlimited_Nm"])
        wc = f"{r['worst_ratio_unlimited']:.2f}"
        if r["diverged_unlimited"]:
            wc = f"diverged ({r['diverged_unlimited']} of 6 runs)"
            pk += " (runs that did not diverge)"
        lines.append(
            f"| {s:g} | {r['worst_ratio']:.2f} | {r['cells_lost']} of 18 | {wc} | {pk} | "
            + " | ".join(_fmt_stable(r["stable"]))
            + " |"
        )
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    (OUT / "kim_shin_sensitivity.md").write_text(text)
    return text


def stability() -> None:
    maps = {command: ks.stability_map(command) for command in ks.COMMANDS}
    ks.write_stability_csv(OUT / "kim_shin_stability.csv", maps)
    print(ks.stability_sentences(maps))


def _label(g: dict) -> str:
    return ", ".join(f"{k.split('.')[1]} = {g[k]:g}" for k in KEYS)


def search() -> None:
    log = open(OUT / "kim_shin_gain_search.log", "w")  # noqa: SIM115 - written as it goes

    def emit(text: str) -> None:
        print(text, flush=True)
        log.write(text + "\n")
        log.flush()

    t0 = time.perf_counter()
    seen: dict[tuple, dict] = {}

    def key_of(g: dict) -> tuple:
        return tuple(round(g[k], 9) for k in KEYS)

    def rank(r: dict) -> tuple:
        return (len(r["unstable_cases"]), r["worst_ratio"])

    def evaluate(g: dict, stage: str) -> dict:
        key = key_of(g)
        if key not in seen:
            r = ks.evaluate_gains(g)
            r["feasible"] = not r["unstable_cases"]
            seen[key] = r
            bad = r["unstable_cases"]
            emit(
                f"[{stage}] {_label(g):55s} worst ratio {r['worst_ratio']:7.3f}, lost {r['cells_lost']:2d}/18, "
                f"clipped samples {r['saturated_samples']:5d}, unstable {len(bad):2d}/18"
                + (f" ({', '.join(bad[:4])}{', ...' if len(bad) > 4 else ''})" if bad else " -> feasible")
            )
        return seen[key]

    emit("Kim & Shin gain search under variant (a); objective and stopping rule in the script's docstring.")
    best, best_r = None, None
    for F in (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0):
        for Fp in (0.0, 3.0, 10.0, 30.0):
            g = dict(zip(KEYS, (F, F, Fp, Fp), strict=True))
            r = evaluate(g, "grid")
            if best_r is None or rank(r) < rank(best_r):
                best, best_r = g, r
    emit(
        f"Best grid point: {_label(best)}, {len(best_r['unstable_cases'])} unstable cases, "
        f"worst ratio {best_r['worst_ratio']:.3f}"
    )
    step, n_eval = 2.0, 0
    while step >= 2**0.25 and n_eval < 40:
        moved = False
        for k in KEYS:
            for cand in (best[k] * step, best[k] / step) if best[k] > 0 else (1.0,):
                g = {**best, k: cand}
                n_eval += key_of(g) not in seen
                r = evaluate(g, f"compass x{step:.3g}")
                if rank(r) < rank(best_r):
                    best, best_r, moved = g, r, True
                    break
            if moved or n_eval >= 40:
                break
        if not moved:
            step = step**0.5  # halve the step in log space: x2, x1.41, x1.19
    feasible = [r for r in seen.values() if r["feasible"]]
    emit(
        f"Stopped (step {step:.3g}, {n_eval} stage-2 evaluations, {len(seen)} in all, {len(feasible)} feasible;"
        f" wall {time.perf_counter() - t0:.0f} s)."
    )
    emit(
        f"Best: {_label(best)}: {len(best_r['unstable_cases'])} unstable cases, worst ratio"
        f" {best_r['worst_ratio']:.3f}, {best_r['cells_lost']} of 18 cells lost."
    )
    wins = [r for r in feasible if r["worst_ratio"] <= 1.0]
    emit(
        "A gain set that wins every cell under (a) and is stable at 1, 2 and 5 ms with every load: "
        + ("found." if wins else "none among the evaluated candidates.")
    )
    if feasible:
        fb = min(feasible, key=rank)
        emit(f"Best feasible: worst ratio {fb['worst_ratio']:.3f}, {fb['cells_lost']} of 18 cells lost.")
    else:
        emit("No evaluated gain set is stable at T = 1, 2 and 5 ms with every load and both commands.")
    log.close()


# The 14 sets the search's previous run judged stable at T = 1, 2 and 5 ms with every load and
# both commands (its log, commit 194cc2e), when the design pose still carried the CPU's BLAS
# rounding; `recheck` evaluates them again with the exact pose.
EARLIER_FEASIBLE = [
    (8000, 16000, 30, 60),
    (4000, 16000, 30, 60),
    (8000, 32000, 30, 60),
    (8000, 16000, 60, 60),
    (8000, 16000, 15, 60),
    (8000, 16000, 30, 30),
    (11313.7, 16000, 30, 60),
    (11313.7, 22627.4, 30, 60),
    (11313.7, 16000, 30, 42.4264),
    (9513.66, 16000, 30, 60),
    (11313.7, 19027.3, 30, 60),
    (11313.7, 16000, 35.6762, 60),
    (9513.66, 16000, 35.6762, 60),
    (11313.7, 19027.3, 35.6762, 60),
]


def recheck() -> str:
    """The earlier run's stable sets evaluated again: benchmarks/output/kim_shin_recheck.md."""
    rows = [
        "| F | M | F' | M' | worst ratio (a) | cells lost | unstable cases |",
        "|---|---|---|---|---|---|---|",
    ]
    stable = []
    for values in EARLIER_FEASIBLE:
        r = ks.evaluate_gains(dict(zip(KEYS, map(float, values), strict=True)))
        bad = r["unstable_cases"]
        if not bad:
            stable.append((r["worst_ratio"], values))
        rows.append(
            "| "
            + " | ".join(f"{v:g}" for v in values)
            + f" | {r['worst_ratio']:.3f} | {r['cells_lost']} of 18 | "
            + (", ".join(bad) if bad else "none")
            + " |"
        )
    best = min(stable) if stable else None
    summary = f"Stable again: {len(stable)} of {len(EARLIER_FEASIBLE)}" + (
        f"; the best, F = {best[1][0]:g}, M = {best[1][1]:g}, F' = {best[1][2]:g}, M' = {best[1][3]:g}, "
        f"has worst ratio {best[0]:.3f}."
        if best
        else "."
    )
    text = "\n".join([*rows, "", summary]) + "\n"
    (OUT / "kim_shin_recheck.md").write_text(text)
    print(text)
    return text


def _replace_block(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf"(<!-- generated:{name} -->\n).*?(<!-- end:{name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"docs/kim_shin1983.md has no generated:{name} block")
    return pattern.sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(2), text)


FIXTURE_TABLES = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "published_tables"


def docs() -> None:
    text = DOC.read_text()
    text = _replace_block(text, "headline", ks.headline(ks.rows_from_tables(FIXTURE_TABLES)))
    maps = ks.read_stability_csv(OUT / "kim_shin_stability.csv")
    text = _replace_block(text, "stability", ks.stability_sentences(maps))
    text = _replace_block(text, "sensitivity", (OUT / "kim_shin_sensitivity.md").read_text())
    log = (OUT / "kim_shin_gain_search.log").read_text().splitlines()
    text = _replace_block(
        text, "search", "\n".join(f"    {line}" for line in log if not line.startswith("["))
    )
    text = _replace_block(text, "recheck", (OUT / "kim_shin_recheck.md").read_text())
    DOC.write_text(text)


if __name__ == "__main__":
    OUT.mkdir(exist_ok=True)
    what = sys.argv[1:] or ["sensitivity", "map", "search", "recheck", "docs"]
    for w in what:
        {"sensitivity": sensitivity, "map": stability, "search": search, "recheck": recheck, "docs": docs}[
            w
        ]()
