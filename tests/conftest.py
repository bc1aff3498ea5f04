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
