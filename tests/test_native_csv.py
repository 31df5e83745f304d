"""The C++ CSV formatter writes Python's bytes: ``"%.<p>g" % x`` for every double, whole files.

The property test draws seeded doubles from every corner (random bit patterns, so every sign,
exponent and NaN payload; subnormals; powers of ten and their neighbours; exact rounding ties)
and compares the native text with Python's formatting byte for byte. The file tests compare
:func:`~adaptarm.output.tables.write_numeric_csv` with and without the extension.
"""

from __future__ import annotations

import numpy as np
import pytest

from adaptarm.output import native_csv, tables
from adaptarm.output.tables import write_numeric_csv

format_rows = native_csv.formatter()
SCENARIO = """\
name = "adaptive"
[robot]
name = "puma560"
[payload]
mass_kg = 2.0
[reference]
type = "sines"
[controller]
type = "egeland"
[simulation]
duration_s = 0.3
sample_period_s = 0.001
"""
needs_native = pytest.mark.skipif(format_rows is None, reason="the native extension is not built")

SPECIAL_BITS = [
    0x7FF8000000000000,  # nan
    0xFFF8000000000000,  # -nan: Python writes "nan", C's printf "-nan"
    0x7FF0000000000001,  # signalling nan
    0xFFFFFFFFFFFFFFFF,  # negative nan, every payload bit
    0x7FF0000000000000,  # inf
    0xFFF0000000000000,  # -inf
    0x0000000000000000,  # 0
    0x8000000000000000,  # -0
    0x0000000000000001,  # the smallest subnormal
    0x000FFFFFFFFFFFFF,  # the largest subnormal
    0x0010000000000000,  # the smallest normal
    0x7FEFFFFFFFFFFFFF,  # the largest double
]
SPECIAL_VALUES = [
    1e100, 1e-5, 1e-4, 1e16, 1e22, 1e23, 1e-100, 1e-300, 1e300, 0.1, 0.5, 1.0, 2.0, 100.0,
    12345678905.0, 12345678915.0, 123456789.25, 123456789.75, 9999999999.5, 9999999998.5,
    0.00012345678905, 2.0**53, 2.0**63, 2.0**64, 1e15 + 0.5, 99999.999995, 0.000099999999995,
]  # fmt: skip


def _bits(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.integers(0, 2**64, n, dtype=np.uint64, endpoint=False).view(np.float64)


def _every_exponent(rng: np.random.Generator, n: int) -> np.ndarray:
    mantissa = rng.integers(1, 2**53, n).astype(np.float64)
    sign = rng.choice([-1.0, 1.0], n)
    return sign * np.ldexp(mantissa, rng.integers(-1074, 1024 - 53, n))


def _decimal_like(rng: np.random.Generator, n: int) -> np.ndarray:
    k = rng.integers(0, 10**11, n).astype(np.float64)
    return k * 10.0 ** rng.integers(-40, 40, n).astype(np.float64) * rng.choice([-1.0, 1.0], n)


def _ties_and_neighbours(rng: np.random.Generator, n: int) -> np.ndarray:
    """Exact ties of the 10th digit (odd*5 times a power of two), and the neighbours of
    (m + 1/2) 10^e and of powers of ten, where the rounding turns."""
    ties = (rng.integers(10**9, 10**10, n) * 10 + 5).astype(np.float64) * np.ldexp(
        1.0, -rng.integers(0, 9, n)
    )
    m = rng.integers(10**9, 10**10, n).astype(np.float64)
    m[::5] = 9999999999.0
    half = (m + 0.5) * 10.0 ** rng.integers(-30, 30, n).astype(np.float64)
    tens = 10.0 ** rng.integers(-320, 309, n).astype(np.float64)
    near = np.concatenate([half, tens])
    steps = rng.integers(-2, 3, near.size)
    near = np.where(steps > 0, np.nextafter(near, np.inf), np.where(steps < 0, np.nextafter(near, 0.0), near))
    return np.concatenate([ties, -ties[::3], near])


def _values(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    specials = np.concatenate([np.array(SPECIAL_BITS, dtype=np.uint64).view(np.float64), SPECIAL_VALUES])
    draws = [_bits(rng, n), _every_exponent(rng, n), _decimal_like(rng, n), _ties_and_neighbours(rng, n)]
    ints = rng.integers(-(10**12), 10**12, n // 4).astype(np.float64)
    return np.concatenate([specials, -specials, *draws, ints])


def _python_lines(values: np.ndarray, precision: int) -> bytes:
    fmt = f"%.{precision}g"
    return "".join(fmt % x + "\n" for x in values.tolist()).encode()


@needs_native
@pytest.mark.parametrize(
    "precision, n", [(10, 40_000), (0, 5_000), (1, 5_000), (6, 5_000), (15, 10_000), (17, 10_000)]
)
def test_every_double_is_formatted_as_python_formats_it(precision, n):
    values = _values(26 + precision, n)
    got = format_rows([values[:, None]], precision)
    if got != _python_lines(values, precision):  # name the first cell that differs
        for x, line in zip(values.tolist(), got.decode().splitlines(), strict=True):
            assert line == f"%.{precision}g" % x, (x.hex(), precision)
    assert got == _python_lines(values, precision)


@needs_native
def test_negative_nan_is_nan_and_exponents_have_two_digits_at_least():
    nans = np.array([0xFFF8000000000000, 0x7FF8000000000000], dtype=np.uint64).view(np.float64)
    row = np.concatenate([nans, [-0.0, np.inf, -np.inf, 1e100, 1e-5, 5e-324, 12345678905.0, 123456789.25]])
    assert format_rows([row[None, :]], 10) == (
        b"nan,nan,-0,inf,-inf,1e+100,1e-05,4.940656458e-324,1.23456789e+10,123456789.2\n"
    )


@needs_native
def test_strided_blocks_are_read_as_numpy_views():
    a = np.arange(60.0).reshape(6, 10) / 7.0
    blocks = [a[::2, 1], a[::2, ::3], a.T[:3, :3].T]  # 1-column, strided, transposed views
    cols = [np.asarray(b).reshape(3, -1) for b in blocks]
    expected = "".join(",".join(f"{x:.10g}" for x in row) + "\n" for row in np.hstack(cols).tolist())
    assert format_rows(cols, 10) == expected.encode()
    with pytest.raises(ValueError, match="different row counts"):
        format_rows([a, a[:2]], 10)
    with pytest.raises(ValueError, match="precision"):
        format_rows([a], native_csv.MAX_PRECISION + 1)


def _table(seed: int, n: int) -> tuple[list[str], list[np.ndarray]]:
    """A table of every kind of cell in four blocks: 1-D, 2-D, a strided view and a float32 one."""
    rng = np.random.default_rng(seed)
    v = _values(seed, n)[: 4 * n]
    rng.shuffle(v)
    wide = v[: 3 * n].reshape(n, 3)
    blocks = [np.arange(n) * 1e-3, wide, v[3 * n : 4 * n : 1], v[: 2 * n].reshape(n, 2)[:, ::-1]]
    blocks.append(rng.standard_normal((n, 2)).astype(np.float32))
    return [f"c{i}" for i in range(9)], blocks


@needs_native
@pytest.mark.parametrize("chunk", [1, 7, 1024])
def test_the_native_file_is_the_python_file(tmp_path, monkeypatch, chunk):
    monkeypatch.setattr(tables, "CHUNK_ROWS", chunk)
    header, blocks = _table(3, 2500 if chunk == 1024 else 300)
    fast = write_numeric_csv(tmp_path / "fast.csv", header, blocks, native=True)
    slow = write_numeric_csv(tmp_path / "slow.csv", header, blocks, native=False)
    assert fast.read_bytes() == slow.read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))


@needs_native
def test_integer_and_bool_blocks_are_written_as_savetxt_writes_them(tmp_path):
    n = 50
    blocks = [np.arange(n) * 2**60, np.arange(n) % 2 == 0, np.arange(-n, n).reshape(n, 2).astype(np.int8)]
    fast = write_numeric_csv(tmp_path / "fast.csv", ["a", "b", "c", "d"], blocks, native=True)
    slow = write_numeric_csv(tmp_path / "slow.csv", ["a", "b", "c", "d"], blocks, native=False)
    assert fast.read_bytes() == slow.read_bytes()


def test_a_run_writes_the_same_file_without_the_extension(tmp_path, monkeypatch):
    import adaptarm

    (tmp_path / "s.toml").write_text(SCENARIO)
    res = adaptarm.run(adaptarm.load_scenario(tmp_path / "s.toml"))
    fast = res.to_csv(tmp_path / "fast.csv")
    monkeypatch.setattr(native_csv, "formatter", lambda: None)  # as if the extension were not built
    slow = res.to_csv(tmp_path / "slow.csv")
    assert fast.read_bytes() == slow.read_bytes()
    assert fast.read_text() == res.to_csv()
    with pytest.raises(ValueError, match="the extension is not built"):
        write_numeric_csv(tmp_path / "x.csv", ["a"], [np.zeros(3)], native=True)


def test_other_formats_and_dtypes_go_to_savetxt(tmp_path):
    a = np.linspace(-1.0, 1.0, 12).reshape(4, 3)
    for fmt in ("%.3f", "%10.4g", "%.41g", "%.10e"):
        path = write_numeric_csv(tmp_path / "x.csv", ["a", "b", "c"], [a], fmt=fmt)
        expected = "a,b,c\n" + "".join(",".join(fmt % x for x in row) + "\n" for row in a.tolist())
        assert path.read_text() == expected
        with pytest.raises(ValueError, match="is not '%.<p>g'"):
            write_numeric_csv(tmp_path / "y.csv", ["a", "b", "c"], [a], fmt=fmt, native=True)
    with pytest.raises(ValueError, match="not of real numbers"):
        write_numeric_csv(tmp_path / "y.csv", ["a"], [a[:, 0].astype(complex)], native=True)
    assert not (tmp_path / "y.csv").exists()


@needs_native
def test_a_table_of_no_columns_is_its_header(tmp_path):
    fast = write_numeric_csv(tmp_path / "f.csv", [], [], native=True)
    assert fast.read_bytes() == write_numeric_csv(tmp_path / "s.csv", [], [], native=False).read_bytes()


@pytest.mark.parametrize("native", [False, pytest.param(True, marks=needs_native)])
def test_a_table_of_no_rows_is_its_header(tmp_path, native):
    # a run that stops at its first sample logs zero rows of every column (1-D and 2-D blocks)
    blocks = [np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2, 1), dtype=np.int64)]
    path = write_numeric_csv(tmp_path / "z.csv", ["t", "a", "b", "c", "d"], blocks, native=native)
    assert path.read_text() == "t,a,b,c,d\n"


def test_blocks_of_different_rows_are_refused_and_nothing_is_written(tmp_path):
    with pytest.raises(ValueError, match=r"blocks of \[2, 3\] rows"):
        write_numeric_csv(tmp_path / "bad.csv", ["t", "a"], [np.ones(3), np.ones(2)])
    with pytest.raises(ValueError, match="scalar"):
        write_numeric_csv(tmp_path / "bad.csv", ["t"], [np.float64(1.0)])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("backend", ["python", pytest.param("native", marks=needs_native)])
def test_a_run_that_diverges_in_its_pre_roll_writes_a_header_only_series(tmp_path, backend):
    # Such a run logs no sample at all; its time series used to fail with NumPy's reshape error.
    from adaptarm.scenario import build, scenarios

    path = tmp_path / "s.toml"
    path.write_text(
        'name = "prediv"\n[robot]\nname = "puma560"\n[controller]\ntype = "pd_gravity"\n'
        "kp_Nm_per_rad = 1e9\nkd_Nms_per_rad = 1e7\n[simulation]\nduration_s = 0.5\npre_roll_s = 0.5\n"
        f'backend = "{backend}"\n'
    )
    res = build.run(scenarios.load(path))
    assert res.status == "diverged" and len(res.t) == 0
    lines = res.to_csv(tmp_path / "timeseries.csv").read_text().splitlines()
    assert len(lines) == 1 and lines[0].startswith("t_s,q_rad_1,")
    assert res.to_csv() == lines[0] + "\n"
    assert res.metrics()["samples"] == 0
    names, table = res.columns()
    assert table.shape == (0, len(names))
    with np.load(res.to_npz(tmp_path / "timeseries.npz")) as z:
        assert list(z.files) == names and all(z[k].shape == (0,) for k in names)
    pytest.importorskip("pyarrow")
    assert len(res.to_pandas()) == 0
    import pyarrow.parquet as pq

    t = pq.read_table(res.to_parquet(tmp_path / "timeseries.parquet"))
    assert t.num_rows == 0 and t.column_names == names
