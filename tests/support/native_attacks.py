"""Hostile calls of every binding of the native core (``adaptarm_native``): wrong sizes, kinds
and non-finite values for every argument (issue #25, "segfaults and unchecked native calls").

Each binding must raise ``ValueError`` on a violated size, kind or value and must never crash the
interpreter. A crash cannot be caught in-process, so the calls run in a child process
(``python -m support.native_attacks ...``) that prints one line per call; the parent
(:func:`run_fixed`, :func:`run_binding_campaign`) reads the lines and names the call a crash
interrupted.

- :func:`fixed_attacks`: the deterministic list (every binding, every argument, every kind of
  violation), each marked ``must_refuse`` (a violation) or not (a legal edge value that must
  only not crash);
- :func:`random_attack`: the seeded binding-mutation category of the campaign
  (:mod:`support.reliability`): one argument of one binding mutated, then the loop run, the
  outcome counted as refused / ran / diverged / traceback / nan.

A wrong Python type or number of dimensions (a string for an array, a vector for a matrix) is
nanobind's ``TypeError`` and is not attacked here. The model text archives are attacked with text
that is no archive (refused); an archive whose numbers were edited can crash Pinocchio's own
loader (``pin.Model().loadFromString`` crashes the same way), so edited archives are not attacked:
the archives come from ``pin.Model.saveToString`` of a validated :class:`~adaptarm.model.robots.Robot`.
"""

from __future__ import annotations

import random
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

# The base cases: a scenario file and overrides per native controller (and estimator) type.
CASES = {
    "ComputedTorque": ("egeland-position.toml", {"controller.type": "computed_torque"}),
    "PDGravity": ("egeland-position.toml", {"controller.type": "pd_gravity"}),
    "EgelandAdaptiveCT": ("egeland-position.toml", {}),
    "EgelandAdaptiveCT pv": ("egeland-velocity.toml", {}),
    "EgelandAdaptiveCT p4": ("egeland-puma560-p4.toml", {}),
    "EgelandAdaptiveCT rls": ("egeland-position.toml", {"estimator.type": "rls"}),
    # estimator.clipped_torque = "applied" (the default) under clipped torques: torque_limits_Nm given
    "EgelandAdaptiveCT applied": ("egeland-position.toml", {"simulation.torque_limits": "clip"}),
    "SlotineLi": ("egeland-position.toml", {"controller.type": "slotine_li", "estimator.type": "gradient"}),
    "CraigHsuSastry": (
        "egeland-position.toml",
        {"controller.type": "craig_hsu_sastry", "estimator.type": "gradient"},
    ),
    "KimShinAMFC": ("kim-shin-step.toml", {}),
    "KimShinAMFC full": ("kim-shin-step.toml", {"controller.decoupled": False}),
}
# Legal edge values (must only not crash): +-inf bounds, no-noise arrays, unused parameters.
OPTIONAL_EMPTY = {"theta_min", "theta_max", "noise_q", "noise_qd", "torque_limits_Nm"}
FRICTION = ("viscous", "coulomb", "smoothing", "a", "b", "c")  # optional for kind 0 (none)
KIM_SHIN_VECTORS = (
    "F",
    "F_prime",
    "M",
    "M_prime",
    "N",
    "G_position",
    "G_velocity",
)  # optional: full matrices
KIM_SHIN_MATRICES = ("F_mat", "F_prime_mat", "M_mat", "M_prime_mat", "N_mat", "G_mat")  # optional: decoupled
TORQUE_LIMITS = {"tau_limits", "torque_limits_Nm"}  # >= 0, +inf: no limit
INF_OK = {
    "theta_min",
    "theta_max",
    *TORQUE_LIMITS,
    "velocity_filter_cutoff_hz",
    "trace_limit",
    "max_speed_rad_s",
}
# Scalars that must be > 0, and those that must be >= 0.
POSITIVE = {
    "h",
    "velocity_filter_cutoff_hz",
    "trace_limit",
    "forgetting",
    "sample_period_s",
    "plant_step_s",
    "max_speed_rad_s",
}
NON_NEGATIVE = {"dead_zone", "position_resolution_rad"}
# Integer kinds and counts with values outside their range.
BAD_INTS = {
    "friction_kind": [-1, 3, 99],
    "tool_joint": [-1, 0, 99],
    "n_pre": [-1, 10**9],
    "steps_per_sample": [-1, 0, 2**31 - 1],
    "torque_limits": [-1, 3, 99],
}


@dataclass
class Case:
    """One native controller with its plant and loop: the binding's valid keyword arguments."""

    name: str
    binding: str
    plant: dict
    controller: dict
    loop: dict
    n: int


def plan_of(name: str, **over):
    """The :class:`~adaptarm.sim.loop.LoopPlan` of case ``name`` (0.03 s, no pre-roll), overrides applied."""
    from adaptarm.output.paths import scenario_dir
    from adaptarm.scenario import build, scenarios
    from adaptarm.sim.loop import plan_loop

    path, base = CASES[name]
    sc = scenarios.load(scenario_dir() / path).with_overrides(
        {**base, "simulation.duration_s": 0.03, "simulation.pre_roll_s": 0.0, **over}
    )
    setup = build.build(sc)
    s = sc.simulation
    return plan_loop(
        setup.plant,
        setup.controller,
        setup.reference,
        duration_s=s.duration_s,
        sample_period_s=s.sample_period_s,
        plant_step_s=s.plant_step_s,
        measurement=setup.measurement,
        torque_limits=s.torque_limits,
        events=setup.events,
        rng=setup.rng,
        q0_rad=None,
        qd0_rad_s=None,
        pre_roll_s=0.0,
        max_speed_rad_s=1e3,
        scenario=sc.name,
    )


def _case(name: str) -> Case:
    from adaptarm.sim import native
    from adaptarm.sim.plant import Plant

    plan = plan_of(name)
    li = native.loop_input(plan)
    loop = {f: getattr(li, f) for f in type(li).FIELDS}
    binding = type(plan.controller).__name__
    return Case(
        name,
        binding,
        Plant(plan.robots[0]).native_args(),
        plan.controller.native_args(),
        loop,
        plan.plant.n,
    )


def _friction_plant(base: dict, kind: int) -> dict:
    n = len(base["viscous"])
    one = np.ones(n)
    return base | {
        "friction_kind": kind,
        "viscous": 0.5 * one,
        "coulomb": 0.2 * one,
        "smoothing": 0.05 * one,
        "a": one,
        "b": 5.0 * one,
        "c": 0.02 * one,
    }


# ------------------------------------------------------------------------ the calls
def _loop(nat, case: Case, loop: dict):
    li = nat.LoopInput()
    for k, v in loop.items():
        setattr(li, k, v)
    return li


def _run(nat, case: Case, *, plant=None, controller=None, loop=None, plants=None) -> str:
    """Build the plant(s), the controller and the loop, run it; the outcome of a finished call."""
    plant = case.plant if plant is None else plant
    controller = case.controller if controller is None else controller
    p = nat.Plant(**plant)
    c = getattr(nat, case.binding)(**controller)
    n_plants = len(case.loop["switch_k"]) + 1  # one per payload state of the valid loop
    out = nat.run(
        [p] * n_plants if plants is None else plants, c, _loop(nat, case, case.loop if loop is None else loop)
    )
    if out["diverged"]:
        return "diverged"
    k = int(out["k_end"])
    arrays = [out["q"][:k], out["qd"][:k], out["tau"][:k], *(s[:k] for s in out["signals"])]
    return "ran" if all(np.all(np.isfinite(a)) for a in arrays) else "nan"


def _finite(*values) -> str:
    return "ran" if all(np.all(np.isfinite(v)) for v in values) else "nan"


def _optional(args: dict) -> set[str]:
    """The arguments of ``args`` that may be empty: unused parameters, no bound, no noise."""
    out = set(OPTIONAL_EMPTY)
    if args.get("friction_kind") == 0:
        out |= set(FRICTION)
    if "decoupled" in args:
        out |= set(KIM_SHIN_MATRICES if args["decoupled"] else KIM_SHIN_VECTORS)
    return out


def _mutations(
    name: str, value, *, optional: set[str] = OPTIONAL_EMPTY, rng: random.Random | None = None
) -> list[tuple[str, object, bool]]:
    """``(label, bad value, must_refuse)`` for one argument (all of them, or one drawn by ``rng``)."""
    out: list[tuple[str, object, bool]] = []
    if isinstance(value, bool):
        out.append(("flipped", not value, False))
    elif isinstance(value, int):
        out += [(f"= {v}", v, True) for v in BAD_INTS.get(name, [])]
        if name == "switch_k" or not BAD_INTS.get(name):
            out += [(f"= {v}", v, False) for v in (0, 1, 7)]
    elif isinstance(value, float):
        out.append(("= nan", float("nan"), True))
        out.append(("= inf", float("inf"), name not in INF_OK and name != "acceleration_filter_cutoff_hz"))
        out.append(("= -inf", float("-inf"), name in POSITIVE))
        out.append(("= -1", -1.0, name in POSITIVE | NON_NEGATIVE))
        out.append(("= 0", 0.0, name in POSITIVE))
        out.append(("= 1e300", 1e300, name in ("sample_period_s", "plant_step_s")))
    elif isinstance(value, str):
        if name in ("model", "bare_model"):
            out += [("garbage text", "22 serialization::archive 19 garbage", True), ("empty text", "", True)]
    elif isinstance(value, list):  # switch_k
        out += [("one entry more", [*value, 0], True), ("one entry less", value[:-1], bool(value))]
    else:
        a = np.asarray(value, dtype=float)
        out += _array_mutations(name, a, optional=optional)
    if rng is not None:
        return [rng.choice(out)] if out else []
    return out


def _array_mutations(
    name: str, a: np.ndarray, *, optional: set[str] = OPTIONAL_EMPTY
) -> list[tuple[str, object, bool]]:
    out: list[tuple[str, object, bool]] = []
    if a.size == 0:  # an empty optional argument, filled: some sizes are legal, none may crash
        if a.ndim == 1:
            out += [
                ("3 entries instead of none", np.ones(3), False),
                ("nan instead of none", np.full(1, np.nan), True),
            ]
        else:
            out.append(("(2, n + 1) instead of none", np.ones((2, a.shape[1] + 1)), True))
        return out
    if a.ndim == 1:
        out += [("one entry less", a[:-1].copy(), True), ("one entry more", np.append(a, 1.0), True)]
    else:
        out += [
            ("one row less", a[:-1].copy(), True),
            ("one column less", np.ascontiguousarray(a[:, :-1]), True),
            ("one row more", np.vstack([a, a[-1:]]), True),
            ("one row and column more", np.pad(a, ((0, 1), (0, 1)), mode="edge"), True),
        ]
    out.append(("empty", np.zeros((0,) * a.ndim), name not in optional))
    for label, bad in (("nan", np.nan), ("inf", np.inf), ("-inf", -np.inf)):
        b = a.copy()
        b.flat[b.size // 2] = bad
        refuse = label == "nan" or name not in INF_OK or (name in TORQUE_LIMITS and label == "-inf")
        out.append((f"one entry {label}", b, refuse))
    return out


def _calls(nat, case: Case, *, plant_and_loop: bool):
    """``(label, call, must_refuse)`` of every argument of every binding of ``case`` (the plant's
    and the loop's only with ``plant_and_loop``: they are the same bindings in every case)."""
    n = case.n
    for arg, value in case.plant.items() if plant_and_loop else ():
        for label, bad, refuse in _mutations(arg, value, optional=_optional(case.plant)):
            yield (
                f"Plant.{arg} {label}",
                (lambda a=arg, b=bad: _run(nat, case, plant=case.plant | {a: b})),
                refuse,
            )
    for arg, value in case.controller.items():
        for label, bad, refuse in _mutations(arg, value, optional=_optional(case.controller)):
            yield (
                f"{case.binding}.{arg} {label}",
                lambda a=arg, b=bad: _run(nat, case, controller=case.controller | {a: b}),
                refuse,
            )
    for arg, value in case.loop.items() if plant_and_loop else ():
        for label, bad, refuse in _mutations(arg, value):
            yield (
                f"run: LoopInput.{arg} {label}",
                (lambda a=arg, b=bad: _run(nat, case, loop=case.loop | {a: b})),
                refuse,
            )
    yield "run: no plant", lambda: _run(nat, case, plants=[]), True
    yield "run: a None plant", lambda: _run(nat, case, plants=[None]), True
    yield from _method_calls(nat, case, n)


def _method_calls(nat, case: Case, n: int):
    """reset, step, rk4, acceleration: wrong sizes and non-finite values of every argument."""
    q, T = np.asarray(case.loop["q0"]), case.loop["sample_period_s"]
    pv = case.controller.get("position_velocity", False)

    def fresh():
        return getattr(nat, case.binding)(**case.controller)

    def ready():
        c = fresh()
        c.reset(0.0, q, np.zeros(n), T)
        return c

    def step(c, **over):
        args = {
            "t_s": 0.0,
            "q": q,
            "qd": np.zeros(n),
            "q_ref": q,
            "qd_ref": np.zeros(n),
            "qdd_ref": np.zeros(n),
        }
        args |= {"r": q} | over
        return _finite(c.step(**args))

    yield f"{case.binding}.step before reset", lambda: step(fresh()), True
    yield f"{case.binding}.step qd None", lambda: step(ready(), qd=None), pv
    yield f"{case.binding}.step torque_clipped", lambda: step(ready(), torque_clipped=True), False
    yield f"{case.binding}.state before reset", lambda: _finite(*fresh().state().values()), True

    def state_after_steps():
        c = ready()
        step(c)
        step(c, torque_clipped=True)
        return _finite(*c.state().values())

    yield f"{case.binding}.state after reset and steps", state_after_steps, False
    for arg in ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "r"):
        for label, bad, refuse in _array_mutations(arg, np.ones(n)):
            yield f"{case.binding}.step {arg} {label}", (lambda a=arg, b=bad: step(ready(), **{a: b})), refuse
    for arg, base in (("q", q), ("qd", np.zeros(n))):
        for label, bad, refuse in _array_mutations(arg, np.asarray(base, dtype=float) + 1.0):
            kw = {"t_s": 0.0, "q": q, "qd": np.zeros(n), "sample_period_s": T} | {arg: bad}
            yield f"{case.binding}.reset {arg} {label}", (lambda kw=kw: fresh().reset(**kw) or "ran"), refuse
    for bad in (np.nan, np.inf, -np.inf, -1.0, 0.0):
        kw = {"t_s": 0.0, "q": q, "qd": np.zeros(n), "sample_period_s": bad}
        yield (
            f"{case.binding}.reset sample_period_s = {bad}",
            (lambda kw=kw: fresh().reset(**kw) or "ran"),
            True,
        )
    yield f"{case.binding}.reset t_s = nan", (lambda: fresh().reset(np.nan, q, np.zeros(n), T) or "ran"), True

    def plant_call(method: str, **over):
        p = nat.Plant(**case.plant)
        args = {"q": q, "v": np.zeros(n), "tau": np.zeros(n)} | over
        if method == "rk4":
            return _finite(*p.rk4(args["q"], args["v"], args["tau"], args.get("h", T)))
        return _finite(p.acceleration(args["q"], args["v"], args["tau"]))

    for method in ("rk4", "acceleration"):
        for arg in ("q", "v", "tau"):
            for label, bad, refuse in _array_mutations(arg, np.ones(n)):
                yield (
                    f"Plant.{method} {arg} {label}",
                    (lambda m=method, a=arg, b=bad: plant_call(m, **{a: b})),
                    refuse,
                )
    for bad in (np.nan, np.inf, -np.inf, -1.0, 0.0):
        yield f"Plant.rk4 h = {bad}", (lambda b=bad: plant_call("rk4", h=b)), True


def _floor_calls(nat, case: Case):
    model = case.plant["model"]
    for number, repeat, refuse in (
        (0, 1, True),
        (-1, 1, True),
        (2**31 - 1, 1, True),
        (1, 0, True),
        (1, 10**6, True),
    ):
        yield (
            f"floor_step_us number = {number} repeat = {repeat}",
            (lambda a=number, b=repeat: _finite(nat.floor_step_us(model, a, b))),
            refuse,
        )
    yield "floor_step_us model garbage", (lambda: _finite(nat.floor_step_us("garbage", 1, 1))), True


def _csv_calls(nat):
    """``format_csv_rows``: precisions out of range and blocks of different row counts are refused;
    empty, strided, reversed and non-finite blocks and the extreme precisions only run."""
    a = np.array([[np.nan, -np.inf, 5e-324], [-0.0, 1e308, -1e-310]])

    def fmt(blocks, precision) -> str:
        nat.format_csv_rows(blocks, precision).decode("ascii")
        return "ran"

    for precision, refuse in ((-1, True), (41, True), (-(2**31), True), (0, False), (40, False)):
        yield f"format_csv_rows precision = {precision}", (lambda p=precision: fmt([a], p)), refuse
    legal = {
        "no blocks": [],
        "no rows": [np.zeros((0, 3))],
        "no columns": [np.zeros((2, 0))],
        "strided and reversed": [a[:, ::-2], a[::-1], a.T[:2].T],
    }
    for label, blocks in legal.items():
        yield f"format_csv_rows {label}", (lambda b=blocks: fmt(b, 10)), False
    yield "format_csv_rows blocks of 2 and 1 rows", (lambda: fmt([a, a[:1]], 10)), True
    yield "format_csv_rows no rows beside rows", (lambda: fmt([np.zeros((0, 3)), a], 10)), True


def fixed_attacks(nat) -> list[tuple[str, Callable[[], str], bool]]:
    """Every binding, every argument: ``(label, call, must_refuse)``."""
    attacks = []
    for name in CASES:
        case = _case(name)
        attacks += list(
            _calls(nat, case, plant_and_loop=name in ("ComputedTorque", "EgelandAdaptiveCT", "KimShinAMFC"))
        )
        if name == "ComputedTorque":  # the friction plants: kinds 1 and 2 with their parameters
            for kind in (1, 2):
                fcase = Case(
                    f"friction {kind}",
                    case.binding,
                    _friction_plant(case.plant, kind),
                    case.controller,
                    case.loop,
                    case.n,
                )
                attacks.append((f"Plant friction {kind} valid", lambda c=fcase: _run(nat, c), False))
                for arg in ("viscous", "coulomb", "smoothing", "a", "b", "c"):
                    used = (kind == 1) == (arg in ("viscous", "coulomb", "smoothing"))
                    bad = fcase.plant | {arg: np.zeros(0)}
                    attacks.append(
                        (
                            f"Plant friction {kind} {arg} empty",
                            lambda c=fcase, b=bad: _run(nat, c, plant=b),
                            used,
                        )
                    )
            attacks += list(_floor_calls(nat, case))
            attacks += list(_csv_calls(nat))
            other = _case("EgelandAdaptiveCT p4")  # a plant of another arm: 6 joints, the controller 3
            six = nat.Plant(**other.plant)
            attacks.append(
                (
                    "run: a 6-joint plant under a 3-joint controller",
                    lambda c=case, s=six: _run(nat, c, plants=[s]),
                    True,
                )
            )
    return attacks


def _outcome(call: Callable[[], str]) -> str:
    try:
        return call()
    except ValueError as exc:
        return "refused" if "\n" not in str(exc) else "traceback"
    except Exception as exc:  # noqa: BLE001 - anything else is a bug
        return f"traceback {type(exc).__name__}: {exc}".replace("\n", " ")


# ------------------------------------------------------------------ the random category
def random_attack(nat, cases: list[Case], rng: random.Random) -> Callable[[], str]:
    """One seeded binding mutation: one argument of the plant, the controller or the loop input,
    or of a per-call method, mutated (wrong size, non-finite, out-of-range kind, huge, negative)."""
    case = rng.choice(cases)
    where = rng.choice(["plant", "controller", "controller", "loop", "loop", "method"])
    if where == "method":
        calls = list(_method_calls(nat, case, case.n))
        return rng.choice(calls)[1]
    args = getattr(case, where)
    arg = rng.choice(sorted(args))
    muts = _mutations(arg, args[arg], optional=_optional(args), rng=rng)
    if not muts:
        return lambda: _run(nat, case)
    bad = muts[0][1]
    return lambda: _run(nat, case, **{where: args | {arg: bad}})


def _selftest_attacks() -> list[tuple[str, Callable[[], str], bool]]:
    """The harness's own check: a refusal, a segmentation fault, then a call that runs."""
    import ctypes

    def refuse() -> str:
        raise ValueError("x: refused")

    return [
        ("refuses", refuse, True),
        ("segfaults", lambda: str(ctypes.string_at(0)), False),
        ("runs", lambda: "ran", False),
    ]


def _child(argv: list[str]) -> int:
    import adaptarm_native as nat

    if argv[0] in ("fixed", "selftest"):
        start = int(argv[1])
        attacks = fixed_attacks(nat) if argv[0] == "fixed" else _selftest_attacks()
        print(f"count {len(attacks)}", flush=True)
        for i in range(start, len(attacks)):
            label, call, refuse = attacks[i]
            print(f"start {i}", flush=True)
            print(f"result {i} {int(refuse)} {_outcome(call)} | {label}", flush=True)
        return 0
    seed, count, start = (int(x) for x in argv[1:4])
    rng = random.Random(seed)
    cases = [_case(name) for name in CASES]
    attacks = [random_attack(nat, cases, rng) for _ in range(count)]
    for i in range(start, count):
        print(f"start {i}", flush=True)
        print(f"result {i} 0 {_outcome(attacks[i])} | random", flush=True)
    return 0


def _drive(args: list[str], total: int | None = None) -> list[tuple[int, bool, str, str]]:
    """Run the child from index 0, restarting it after the call a crash interrupted (counted as
    ``crash (exit N)``); returns ``(index, must_refuse, outcome, label)`` per call."""
    results: list[tuple[int, bool, str, str]] = []
    start = 0
    while total is None or start < total:
        cmd = [sys.executable, "-m", "support.native_attacks", *args, str(start)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=HERE.parent, timeout=900)
        last_start = None
        for line in proc.stdout.splitlines():
            word, _, rest = line.partition(" ")
            if word == "count":
                total = int(rest)
            elif word == "start":
                last_start = int(rest)
            elif word == "result":
                i, refuse, tail = rest.split(" ", 2)
                outcome, _, label = tail.partition(" | ")
                results.append((int(i), refuse == "1", outcome, label))
                last_start = None
        if proc.returncode == 0:
            break
        if last_start is None:  # died outside a call: report it and stop
            raise RuntimeError(f"native attack child failed (exit {proc.returncode}): {proc.stderr[-2000:]}")
        results.append((last_start, False, f"crash (exit {proc.returncode})", "?"))
        start = last_start + 1
    return results


def run_fixed() -> list[tuple[int, bool, str, str]]:
    """The deterministic attacks in a child process: ``(index, must_refuse, outcome, label)``."""
    return _drive(["fixed"])


def run_binding_campaign(n: int, seed: int) -> Counter:
    """The seeded binding-mutation category: ``n`` mutations, outcomes counted; a crash (exit 139)
    counts as ``traceback``."""
    counts: Counter = Counter()
    for _, _, outcome, _ in _drive(["random", str(seed), str(n)], total=n):
        counts["traceback" if outcome.startswith(("traceback", "crash")) else outcome] += 1
    return counts


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))
