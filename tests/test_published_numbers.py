"""The published numbers: `make run`'s tables equal the committed fixture to 1e-9 relative.

A refactor must not move a reproduced number. The fixture in ``tests/fixtures/published_tables``
was written by ``adaptarm reproduce`` before the renovation; regenerate it only for a change
that is meant to change results, and say so in the CHANGELOG. Wall-clock columns are skipped.
"""

import math
from pathlib import Path

import pytest

from adaptarm.cli import main
from adaptarm.output.tables import read_csv

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "published_tables"
TIMING_COLUMNS = {"step_median_us"}


@pytest.fixture(scope="module")
def fresh_tables(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out)]) == 0
    return out / "tables"


def _close(a: str, b: str) -> bool:
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    return math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12)


@pytest.mark.parametrize("name", sorted(p.name for p in FIXTURE.glob("*.csv")))
def test_reproduced_table_equals_the_published_fixture(name, fresh_tables):
    head_a, rows_a = read_csv(FIXTURE / name)
    head_b, rows_b = read_csv(fresh_tables / name)
    assert head_a == head_b and len(rows_a) == len(rows_b)
    skip = {i for i, h in enumerate(head_a) if h in TIMING_COLUMNS}
    for k, (ra, rb) in enumerate(zip(rows_a, rows_b, strict=True)):
        for i, (a, b) in enumerate(zip(ra, rb, strict=True)):
            if i not in skip:
                assert _close(a, b), f"{name} row {k + 2}, {head_a[i]}: published {a}, now {b}"
