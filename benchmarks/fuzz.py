"""The full fuzz campaign (`make fuzz`): regenerates the tables of docs/reliability.md.

- the seeded mutation campaign at 100 inputs per category (the subset `make test` checks),
- the same campaign at 500 per category (4000 mutated scenarios),
- the hostile catalogue by family plus the signal and worker-loss attacks.

Exits 1 if any input ended in a traceback, a NaN result or a wrong verdict.
Usage: python benchmarks/fuzz.py [docs/reliability.md]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from support import hostile, reliability  # noqa: E402

BAD = ("nan", *(v for v in hostile.VERDICTS if v not in ("handled", "skipped")))


def _replace(doc: Path, begin: str, end: str, table: str) -> None:
    text = doc.read_text()
    a, b = text.index(begin) + len(begin), text.index(end)
    doc.write_text(text[:a] + "\n" + table + "\n" + text[b:])


def main(doc: str = "docs/reliability.md") -> int:
    path = Path(doc)
    t0 = time.perf_counter()
    subset = reliability.run_campaign(100)
    _replace(path, reliability.BEGIN, reliability.END, reliability.counts_markdown(subset))
    full = reliability.run_campaign(500)
    _replace(
        path,
        "<!-- full campaign table: begin -->",
        "<!-- full campaign table: end -->",
        reliability.counts_markdown(full),
    )
    with tempfile.TemporaryDirectory() as root:
        fam = hostile.run_campaign(Path(root))
        fam["signals and worker loss"] = hostile.run_signal_campaign(Path(root))
    _replace(path, hostile.BEGIN, hostile.END, hostile.counts_markdown(fam))
    print(path.read_text())
    bad = sum(c.get(k, 0) for group in (subset, full, fam) for c in group.values() for k in BAD)
    print(f"fuzz campaign: {bad} failures, {time.perf_counter() - t0:.0f} s")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
