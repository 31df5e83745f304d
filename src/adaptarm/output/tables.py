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

__all__ = ["csv_text", "markdown_table", "read_csv", "write_csv"]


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
