"""The one writer (and reader) of CSV and markdown tables.

CSV goes through the standard library's :mod:`csv` module, so a cell holding a comma or a
quote is quoted correctly; ``None`` is written as an empty cell. Markdown tables are the
pipe tables of the reports and docs.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from adaptarm.base.arrays import as_rows

__all__ = ["csv_text", "markdown_table", "read_csv", "write_csv", "write_numeric_csv"]


def _cell(v: Any) -> Any:
    return "" if v is None else v


def csv_text(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """CSV text of a header and rows (``\\n`` line ends)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([_cell(v) for v in row])
    return buf.getvalue()


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """Write a CSV file atomically; returns the text."""
    from adaptarm.output.io import atomic_write_text

    text = csv_text(header, rows)
    atomic_write_text(Path(path), text)
    return text


CHUNK_ROWS = 1024  # rows formatted at a time by write_numeric_csv (bounds its extra memory)


def write_numeric_csv(
    path: str | Path,
    header: Sequence[str],
    blocks: Sequence[Any],
    *,
    fmt: str = "%.10g",
    native: bool | None = None,
) -> Path:
    """Stream a numeric table to a CSV file atomically, a chunk of rows at a time.

    Parameters
    ----------
    path : str or Path
        The file; it appears only once complete.
    header : sequence of str
        Column names (as many as the blocks' columns together).
    blocks : sequence of ndarray, each (N,) or (N, k)
        The columns, side by side; they are never stacked whole, so the extra memory is one
        chunk of :data:`CHUNK_ROWS` rows, not a copy of the table.
    fmt : str
        printf-style format of one cell: with the default the bytes equal
        :func:`csv_text` of ``f"{x:.10g}"`` cells.
    native : bool or None
        Format the cells in C++ (:mod:`adaptarm.output.native_csv`), ``False`` with
        ``numpy.savetxt``; the bytes are the same. ``None`` (the default): native when the
        extension is built, ``fmt`` is ``"%.<p>g"`` and the blocks are real numbers; ``True``
        raises :class:`ValueError` when it cannot be.

    Returns
    -------
    Path
    """
    import numpy as np

    from adaptarm.output.io import atomic_file

    cols = [as_rows(np.asarray(b)) for b in blocks]
    n = len(cols[0]) if cols else 0
    if any(len(c) != n for c in cols):
        raise ValueError(f"blocks of {sorted({len(c) for c in cols})} rows: every block needs the same rows")
    if sum(c.shape[1] for c in cols) != len(header):
        raise ValueError(f"{len(header)} column names for {sum(c.shape[1] for c in cols)} columns")
    fast = _native_rows(cols, fmt, native)
    path = Path(path)
    with atomic_file(path) as raw:
        if fast is None:
            _savetxt_rows(raw, header, cols, fmt)
        else:
            raw.write(csv_text(header, []).encode("utf-8"))
            for a in range(0, n, CHUNK_ROWS):
                raw.write(fast(a, a + CHUNK_ROWS))
    return path


def _savetxt_rows(raw: Any, header: Sequence[str], cols: list[Any], fmt: str) -> None:
    """The pure-Python writer: the header, then ``numpy.savetxt`` a chunk of rows at a time."""
    import numpy as np

    text = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")
    text.write(csv_text(header, []))
    for a in range(0, len(cols[0]) if cols else 0, CHUNK_ROWS):
        np.savetxt(text, np.hstack([c[a : a + CHUNK_ROWS] for c in cols]), fmt=fmt, delimiter=",")
    text.flush()
    text.detach()  # the atomic file syncs and closes the binary file itself


def _native_rows(cols: list[Any], fmt: str, native: bool | None) -> Any:
    """``rows(a, b) -> bytes``, the C++-formatted lines of rows ``a:b``; ``None`` for ``savetxt``.

    The C++ formatter reads float64; other real blocks (bool, integers, float16/32) are converted
    a chunk at a time, the exact conversion ``np.hstack`` would make before ``savetxt``.
    """
    import numpy as np

    from adaptarm.output import native_csv

    if native is False:
        return None
    precision = native_csv.precision_of(fmt)
    format_rows = native_csv.formatter()
    if format_rows is None:
        why = "the extension is not built"
    elif precision is None:
        why = f"fmt {fmt!r} is not '%.<p>g' (p <= {native_csv.MAX_PRECISION})"
    elif not all(c.dtype.kind in "biuf" and c.dtype.itemsize <= 8 for c in cols):
        why = "a block is not of real numbers (bool, integer or float up to float64)"
    else:
        why = ""
    if why:
        if native:
            raise ValueError(f"write_numeric_csv(native=True): {why}")
        return None

    def rows(a: int, b: int) -> bytes:
        return format_rows([np.asarray(c[a:b], dtype=np.float64) for c in cols], precision)

    return rows


def read_csv(path: str | Path) -> tuple[list[str], list[list[str]]]:
    """Header and rows (as strings) of a CSV file written by :func:`write_csv`."""
    with Path(path).open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        return header, [row for row in reader]


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A pipe table: header, separator, one line per row (cells are ``str()``-ed as given)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)
