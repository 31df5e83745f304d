"""Exceptions raised by adaptarm.

Every error a user can trigger with bad input is a :class:`ConfigError`: a one-line message
that names the offending field and the problem. The CLI turns it into exit code 2 without a
traceback.
"""

from __future__ import annotations

import re

__all__ = ["AdaptarmError", "check_array", "ConfigError", "DivergenceError", "Terminated"]


class AdaptarmError(Exception):
    """Base class of all adaptarm errors."""


_LONG_NUMBER = re.compile(r"-?\d{16,}(?:\.\d*)?(?:e[+-]?\d+)?")


def _short_number(match: re.Match) -> str:
    """A number written digit by digit (``f"{1e308:.2f}"``) shown in ``%g`` form instead."""
    try:
        return f"{float(match.group(0)):.6g}"
    except (OverflowError, ValueError):
        return match.group(0)[:12] + "..."


class ConfigError(AdaptarmError, ValueError):
    """Bad input: a scenario key, a constructor argument, a measurement or a CLI option.

    Parameters
    ----------
    field : str
        Dotted name of the offending field, e.g. ``"payload.mass_kg"``.
    problem : str
        What is wrong with it, in a few words.
    source : str, optional
        File the field came from, if any.
    """

    def __init__(self, field: str, problem: str, source: str | None = None) -> None:
        problem = _LONG_NUMBER.sub(_short_number, str(problem))
        self.field = field
        self.problem = problem
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {problem}")


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: workers are stopped and finished outputs kept."""


class DivergenceError(AdaptarmError):
    """A simulation produced a non-finite or absurd signal.

    Attributes
    ----------
    t_s : float
        Simulated time at which the offending value was first seen.
    signal : str
        Name of the first offending signal.
    controller : str
        Name of the controller that was running.
    """

    def __init__(self, t_s: float, signal: str, controller: str, detail: str = "") -> None:
        self.t_s = t_s
        self.signal = signal
        self.controller = controller
        extra = f" ({detail})" if detail else ""
        super().__init__(
            f"diverged at t = {t_s:.4f} s under controller {controller!r}: "
            f"signal {signal!r} is non-finite or out of range{extra}"
        )


def check_array(field: str, value, shape: tuple[int | None, ...], *, finite: bool = True):  # -> np.ndarray
    """Convert ``value`` to a float array of the given shape or raise :class:`ConfigError`.

    ``None`` in ``shape`` accepts any length along that axis.
    """
    import numpy as np

    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, f"expected numbers, got {value!r}") from None
    if arr.ndim == 0 and len(shape) == 1 and shape[0] is not None:
        arr = np.full(shape[0], float(arr))
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        want = "x".join("N" if s is None else str(s) for s in shape)
        raise ConfigError(field, f"expected shape {want}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ConfigError(field, "contains a non-finite value")
    return arr
