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
    path: str | Path, header: Sequence[str], blocks: Sequence[Any], *, fmt: str = "%.10g"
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

    Returns
    -------
    Path
    """
    import numpy as np

    from adaptarm.output.io import atomic_file

    cols = [np.asarray(b).reshape(len(b), -1) for b in blocks]
    n = len(cols[0]) if cols else 0
    if sum(c.shape[1] for c in cols) != len(header):
        raise ValueError(f"{len(header)} column names for {sum(c.shape[1] for c in cols)} columns")
    path = Path(path)
    with atomic_file(path) as raw:
        text = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")
        text.write(csv_text(header, []))
        for a in range(0, n, CHUNK_ROWS):
            np.savetxt(text, np.hstack([c[a : a + CHUNK_ROWS] for c in cols]), fmt=fmt, delimiter=",")
        text.flush()
        text.detach()  # the atomic file syncs and closes the binary file itself
    return path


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
