import tracemalloc
from collections.abc import Callable
from pathlib import Path

import pytest

import ppc_embedded
from ppc_embedded import load_config

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
PACKAGE = Path(ppc_embedded.__file__).resolve().parent


@pytest.fixture
def paper_pf():
    return load_config(CONFIG / "paper_pf.yaml")


@pytest.fixture
def paper_bd():
    return load_config(CONFIG / "paper_bd.yaml")


@pytest.fixture
def robots():
    return load_config(CONFIG / "ir_robots.yaml")


def traced_growth(measure: Callable[[], None], warm: Callable[[], None] | None = None) -> int:
    """Bytes that ppc_embedded's own code holds more after ``measure()`` than before it (after
    ``warm()``, also traced, so that objects kept in fixed slots, e.g. the odometry ring, count
    before and after alike). Snapshots filtered to the package, so that neither the measurement
    (an int of ``get_traced_memory``'s is 32 bytes) nor the test's own objects count. The
    bytecode side of "allocates nothing" is tests/test_allocation.py's."""
    package = [tracemalloc.Filter(True, str(PACKAGE / "*"))]
    tracemalloc.start()
    try:
        if warm is not None:
            warm()
        before = tracemalloc.take_snapshot().filter_traces(package)
        measure()
        after = tracemalloc.take_snapshot().filter_traces(package)
    finally:
        tracemalloc.stop()
    return sum(stat.size_diff for stat in after.compare_to(before, "filename"))
