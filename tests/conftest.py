import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def compare_quick(tmp_path_factory):
    """One ``adaptarm compare --quick`` run shared by every test that reads it: (leaderboard, out)."""
    from adaptarm.studies.compare import run_compare

    out = tmp_path_factory.mktemp("compare-quick")
    return run_compare(out, quick=True, workers=2), out
