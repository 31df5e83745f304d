import os

import numpy as np
import pytest

# A developer's `adaptarm serve` must not run the suite's CLI subprocesses: each test of a
# command runs it in a fresh process (tests/test_cli_server.py lifts this for its own server).
os.environ["ADAPTARM_NO_SERVER"] = "1"


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def compare_quick(tmp_path_factory):
    """One ``adaptarm compare --quick`` run shared by every test that reads it: (leaderboard, out)."""
    from adaptarm.studies.compare import run_compare

    out = tmp_path_factory.mktemp("compare-quick")
    return run_compare(out, quick=True, workers=2), out
