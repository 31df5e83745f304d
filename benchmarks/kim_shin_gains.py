"""Kim & Shin under variant (a): gain sensitivity, stability map and a gain search (slow).

    .venv/bin/python benchmarks/kim_shin_gains.py sensitivity   # ~1 min: table for the docs
    .venv/bin/python benchmarks/kim_shin_gains.py map           # ~1 min: the stability map
    .venv/bin/python benchmarks/kim_shin_gains.py search        # ~10 min: the gain search log
    .venv/bin/python benchmarks/kim_shin_gains.py docs          # rewrite the generated docs blocks

Variant (a) is the paper-faithful setting: no pre-roll, torque clipped at the PUMA 600's
borrowed limits, T = 1 ms for the ratios. Outputs go to benchmarks/output/; ``docs`` copies
them into the marked blocks of docs/kim_shin1983.md.

**The gain search.** Unknowns F, M, F', M' (G = N = 1; only the products matter).
Objective: the worst ratio ours/paper over the 18 cells of Tables II and III under (a) at
T = 1 ms, *subject to* stability (no divergence, every error <= 10 deg) at T = 1, 2 and 5 ms
with all three loads and both commands. Candidates that break the constraint are infeasible,
whatever their ratio.
Stopping rule: (1) every point of the grid F = M in {250, 500, 1000, 2000, 4000, 8000} x
F' = M' in {0, 3, 10, 30}; (2) from the best feasible grid point, a compass search over the
four gains separately (each multiplied and divided by a step, starting at 2; a zero gain
tries 1 instead), moving to the first improving feasible neighbour and halving the step when
none improves; stop when the step falls below 2^(1/4) or after 40 evaluations in stage 2.
A gain set "wins every cell" if its worst ratio is <= 1.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

from adaptarm.experiments import kim_shin1983 as ks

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
    grid, scales, periods, loads = ks.stability_map()
    ks.write_stability_csv(OUT / "kim_shin_stability.csv", grid, scales, periods, loads)
    print(ks.stability_sentence(grid, scales, periods, loads))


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

    def evaluate(g: dict, stage: str) -> dict:
        key = tuple(round(g[k], 9) for k in KEYS)
        if key not in seen:
            r = ks.evaluate_gains(g)
            r["feasible"] = all(r["stable"].values())
            seen[key] = r
            st = ", ".join(f"{t:g} ms {'ok' if ok else 'UNSTABLE'}" for t, ok in r["stable"].items())
            emit(
                f"[{stage}] {_label(g):55s} worst ratio {r['worst_ratio']:7.3f}, lost {r['cells_lost']:2d}/18, "
                f"clipped samples {r['saturated_samples']:5d}, {st} -> {'feasible' if r['feasible'] else 'infeasible'}"
            )
        return seen[key]

    emit("Kim & Shin gain search under variant (a); objective and stopping rule in the script's docstring.")
    best, best_r = None, None
    for F in (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0):
        for Fp in (0.0, 3.0, 10.0, 30.0):
            g = dict(zip(KEYS, (F, F, Fp, Fp), strict=True))
            r = evaluate(g, "grid")
            if r["feasible"] and (best_r is None or r["worst_ratio"] < best_r["worst_ratio"]):
                best, best_r = g, r
    if best is None:
        emit("No grid point is stable at T = 1, 2 and 5 ms with every load: no feasible start.")
    else:
        emit(f"Best feasible grid point: {_label(best)}, worst ratio {best_r['worst_ratio']:.3f}")
        step, n_eval = 2.0, 0
        while step >= 2**0.25 and n_eval < 40:
            moved = False
            for k in KEYS:
                for cand in (best[k] * step, best[k] / step) if best[k] > 0 else (1.0,):
                    g = {**best, k: cand}
                    new = tuple(round(g[x], 9) for x in KEYS) not in seen
                    r = evaluate(g, f"compass x{step:.3g}")
                    n_eval += new
                    if r["feasible"] and r["worst_ratio"] < best_r["worst_ratio"] - 1e-9:
                        best, best_r, moved = g, r, True
                        break
                if moved or n_eval >= 40:
                    break
            if not moved:
                step /= 2.0
        emit(
            f"Stopped (step {step:.3g}, {n_eval} stage-2 evaluations). Best feasible: {_label(best)}, "
            f"worst ratio {best_r['worst_ratio']:.3f}, {best_r['cells_lost']} of 18 cells lost."
        )
        wins = [k for k, r in seen.items() if r["feasible"] and r["worst_ratio"] <= 1.0]
        emit(
            "A gain set that wins every cell under (a) and is stable at 1, 2 and 5 ms: "
            + ("found" if wins else "none among the evaluated candidates")
            + f" ({len(seen)} evaluated, {sum(r['feasible'] for r in seen.values())} feasible;"
            f" wall {time.perf_counter() - t0:.0f} s)."
        )
    log.close()


def _replace_block(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf"(<!-- generated:{name} -->\n).*?(<!-- end:{name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"docs/kim_shin1983.md has no generated:{name} block")
    return pattern.sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(2), text)


def docs() -> None:
    text = DOC.read_text()
    grid, scales, periods, loads = ks.read_stability_csv(OUT / "kim_shin_stability.csv")
    text = _replace_block(text, "stability", ks.stability_sentence(grid, scales, periods, loads))
    text = _replace_block(text, "sensitivity", (OUT / "kim_shin_sensitivity.md").read_text())
    log = (OUT / "kim_shin_gain_search.log").read_text().splitlines()
    text = _replace_block(
        text, "search", "\n".join(f"    {line}" for line in log if not line.startswith("["))
    )
    DOC.write_text(text)


if __name__ == "__main__":
    OUT.mkdir(exist_ok=True)
    what = sys.argv[1:] or ["sensitivity", "map", "search", "docs"]
    for w in what:
        {"sensitivity": sensitivity, "map": stability, "search": search, "docs": docs}[w]()
