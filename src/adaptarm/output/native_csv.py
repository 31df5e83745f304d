"""The C++ formatter of numeric CSV rows, when the extension ``adaptarm_native`` is built.

:func:`adaptarm.output.tables.write_numeric_csv` formats its cells here when it can: the same
bytes as ``numpy.savetxt`` with ``fmt="%.<p>g"`` (Python's ``"%.<p>g" % x`` for every double,
``nan`` for every NaN whatever its sign), several times faster, without the GIL. The output
layer sits below :mod:`adaptarm.sim`, so it cannot reach the extension through
:mod:`adaptarm.sim.native`; this module is the one other importer of ``adaptarm_native`` the
import-linter contract allows, and it exposes that one function only. The extension is imported
on first use (it loads Pinocchio), and its absence is no error: the caller falls back to
``numpy.savetxt``.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["MAX_PRECISION", "formatter", "precision_of"]

MAX_PRECISION = 40  # the largest precision of the C++ formatter (kMaxCsvPrecision)
_FMT = re.compile(r"%\.(\d+)g")


def precision_of(fmt: str) -> int | None:
    """The precision of a cell format the C++ formatter writes, else ``None``.

    Parameters
    ----------
    fmt : str
        A printf-style cell format, e.g. ``"%.10g"``.

    Returns
    -------
    int or None
        ``p`` for exactly ``"%.<p>g"`` with ``p <= MAX_PRECISION``; ``None`` for any other format
        (flags, a width, another conversion), which only ``numpy.savetxt`` writes.
    """
    m = _FMT.fullmatch(fmt)
    if m is None or int(m.group(1)) > MAX_PRECISION:
        return None
    return int(m.group(1))


@functools.cache
def formatter() -> Callable[[Sequence[Any], int], bytes] | None:
    """``adaptarm_native.format_csv_rows``, or ``None`` when the extension is not built (or older).

    Returns
    -------
    callable or None
        ``format_csv_rows(blocks, precision) -> bytes``: the CSV lines of the float64
        ``(rows, cols)`` blocks side by side, each ended by ``\\n``.
    """
    try:
        import adaptarm_native
    except ImportError:
        return None
    return getattr(adaptarm_native, "format_csv_rows", None)
