import tracemalloc
from collections.abc import Callable
from pathlib import Path

import pytest

from ppc_embedded import load_config

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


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
    """Bytes the traced heap grew by over ``measure()`` (after ``warm()``, also traced, so that
    objects kept in fixed slots, e.g. the odometry ring, count before and after alike).
    The bytecode side of "allocates nothing" is tests/test_allocation.py's."""
    tracemalloc.start()
    try:
        if warm is not None:
            warm()
        start, _ = tracemalloc.get_traced_memory()
        measure()
        end, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return end - start
