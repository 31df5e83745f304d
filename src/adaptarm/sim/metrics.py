"""Named, unit-suffixed metric functions: band entry, settling, RMS and peak values.

One definition each, used by :meth:`adaptarm.sim.results.SimResult.metrics` (``metrics.json``),
the paper experiments and ``adaptarm compare``. Arrays are time-major: ``x`` has shape
``(N,)`` or ``(N, p)`` over the sample instants ``t`` (N,).
"""

from __future__ import annotations

import numpy as np

from adaptarm.base.arrays import as_rows

__all__ = [
    "any_per_row",
    "band_entry_time_s",
    "MOVE_EPS",
    "peak_abs",
    "relative_band_entry_time_s",
    "rms",
    "rms_over_columns",
    "settling_time_s",
]

MOVE_EPS = 1e-6  # a coordinate that moves less than this is not "moving" for settling


def band_entry_time_s(t: np.ndarray, x: np.ndarray, target, band) -> float | None:
    """First time after which every column of ``x`` stays within ``band`` of ``target``.

    ``target`` and ``band`` broadcast against ``x``. Returns ``t[0]`` if ``x`` never leaves
    the band and ``None`` if the last sample is outside it. A non-finite sample is outside.
    """
    if len(t) == 0:
        return None
    d = np.asarray(x, float) - target  # a new array: its magnitude in place (one temporary, not two)
    dev = ~(np.abs(d, out=d) <= band)
    outside = dev if dev.ndim == 1 else any_per_row(dev)
    if outside[-1]:
        return None
    idx = np.flatnonzero(outside)
    return float(t[0]) if idx.size == 0 else float(t[idx[-1] + 1])


def relative_band_entry_time_s(
    t: np.ndarray, x: np.ndarray, target: np.ndarray, rel_tol: float, abs_floor: float
) -> float | None:
    """:func:`band_entry_time_s` with the band ``rel_tol * max(|target|, abs_floor)``."""
    target = np.asarray(target, float)
    return band_entry_time_s(t, x, target, rel_tol * np.maximum(np.abs(target), abs_floor))


def settling_time_s(t: np.ndarray, x: np.ndarray, start, final, tol: float = 0.02) -> float | None:
    """Time after which every moving column of ``x`` stays within ``tol`` of its move ``start -> final``.

    The band of a column is ``tol * |final - start|``; columns that move less than
    :data:`MOVE_EPS` are ignored, and a signal with no moving column has settled at 0.
    """
    x = np.asarray(x, float)
    x2 = as_rows(x)
    move = np.abs(np.asarray(final, float) - np.asarray(start, float)).reshape(-1)
    moving = move > MOVE_EPS
    if len(t) < 2:
        return None
    if not moving.any():
        return 0.0
    final_v = np.broadcast_to(np.asarray(final, float).reshape(-1), move.shape)
    cols = x2 if moving.all() else x2[:, moving]  # no copy when every column moves
    return band_entry_time_s(t, cols, final_v[moving], tol * move[moving])


def rms(x: np.ndarray) -> np.ndarray:
    """Root mean square of each column over time."""
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run's signals overflow to inf
        return np.sqrt(np.mean(np.square(x), axis=0))


def peak_abs(x: np.ndarray) -> np.ndarray:
    """Largest magnitude of each column over time.

    ``np.abs(x).max(axis=0)``, taken along the rows of the transposed magnitudes: the same
    values (a maximum does not depend on the order; a NaN wins either way), several times
    faster for the few columns of a joint log than NumPy's reduction down the columns.
    """
    x = np.asarray(x)
    if x.ndim != 2:
        return np.abs(x).max(axis=0)
    rows = np.array(x.T, order="C")  # always a copy: its magnitude is taken in place
    return np.abs(rows, out=rows).max(axis=1)


def any_per_row(mask: np.ndarray) -> np.ndarray:
    """``np.any(mask, axis=1)`` of a 2-D boolean array: one ``|`` per column, not NumPy's reduction
    across each short row (the same booleans, several times faster for a joint log's few columns)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2 or mask.shape[1] == 0:
        return np.any(mask, axis=1)
    out = mask[:, 0].copy()
    for j in range(1, mask.shape[1]):
        out |= mask[:, j]
    return out


def rms_over_columns(rms_per_column) -> float:
    """The RMS over all columns and samples, from per-column RMS values of equal length."""
    r = np.asarray(rms_per_column, float)
    return float(np.sqrt(np.mean(r**2)))
