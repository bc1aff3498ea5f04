"""Options of the HIL suites (here so that pytest registers them however it is started)."""

from __future__ import annotations

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("can", "CAN HIL tests")
    group.addoption(
        "--can-interface",
        default="virtual",
        help="python-can interface for the CAN HIL tests (default virtual; e.g. socketcan)",
    )
    group.addoption(
        "--can-channel",
        default=None,
        help="channel shared by all vehicles (e.g. vcan0); default: one virtual channel per "
        "vehicle, unique per test",
    )
