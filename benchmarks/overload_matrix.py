"""Learning under saturation: ``estimator.clipped_torque`` = freeze / applied / ignore on the overload matrix.

    .venv/bin/python benchmarks/overload_matrix.py        # ~2 min: CSV and the docs block

Writes ``benchmarks/output/overload_matrix.csv`` and the ``generated:overload`` block of
docs/egeland1987.md (``tests/test_egeland.py`` checks the block against the CSV and re-runs cells).
"""

from __future__ import annotations

import re
from pathlib import Path

from adaptarm.output.tables import read_csv, write_csv
from adaptarm.studies.experiments import egeland1987 as eg

OUT = Path(__file__).resolve().parent / "output" / "overload_matrix.csv"
DOC = Path(__file__).resolve().parents[1] / "docs" / "egeland1987.md"


def read_rows(path: Path = OUT) -> list[dict]:
    head, body = read_csv(path)
    return [dict(zip(head, r, strict=True)) for r in body]


def write_docs(rows: list[dict]) -> None:
    text = DOC.read_text()
    pattern = re.compile(r"(<!-- generated:overload -->\n).*?(<!-- end:overload -->)", re.S)
    if not pattern.search(text):
        raise SystemExit("docs/egeland1987.md has no generated:overload block")
    DOC.write_text(pattern.sub(lambda m: m.group(1) + eg.overload_markdown(rows) + "\n" + m.group(2), text))


if __name__ == "__main__":
    rows = eg.overload_matrix()
    write_csv(OUT, eg.OVERLOAD_COLUMNS, ([r[c] for c in eg.OVERLOAD_COLUMNS] for r in rows))
    write_docs(read_rows())
    print(eg.overload_markdown(read_rows()))
