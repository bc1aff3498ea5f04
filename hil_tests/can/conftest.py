"""CAN HIL fixtures: a plant and N nodes as separate objects that talk only through the bus.

Default bus: python-can ``virtual``, one channel per vehicle (unique per test). On a real
SocketCAN channel::

    pytest hil_tests/can --can-interface socketcan --can-channel vcan0

all vehicles share that one channel (node filters are kernel filters). ``-m vcan`` selects the
short lock-step subset meant for the QEMU VM (``hil_tests/vcan_vm/run.sh``).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from can_hil import Platoon, config_path

from bridges.can.bus import open_bus
from bridges.can.plant import CanPlant
from ppc_embedded import PlatoonConfig, load_config


@pytest.fixture
def platoon(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., Platoon]]:
    """``platoon(config_name, faults=..., bus_log=...)`` -> a started lock-step :class:`Platoon`."""
    interface = request.config.getoption("--can-interface")
    shared = request.config.getoption("--can-channel")
    made: list[Platoon] = []

    def make(name: str, *, config: PlatoonConfig | None = None, **plant_kwargs: Any) -> Platoon:
        config = config or load_config(config_path(name))
        prefix = f"ppc-{uuid.uuid4().hex[:8]}"

        def channel(vehicle: int) -> str:
            return shared or f"{prefix}-{vehicle}"

        def open_node_bus(vehicle: int) -> can.BusABC:
            return open_bus(interface, channel(vehicle))

        n = config.vehicles
        plant_buses = (
            [open_bus(interface, shared)] if shared else [open_node_bus(i) for i in range(1, n + 1)]
        )
        states_csv = tmp_path / f"states-{len(made)}.csv"
        plant = CanPlant(config, plant_buses, lockstep=True, states_csv=states_csv, **plant_kwargs)
        p = Platoon(config, plant, {}, open_node_bus, states_csv, plant_buses)
        made.append(p)
        for i in range(1, n + 1):
            p.start_node(i)
        return p

    yield make
    for p in made:
        p.close()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "large: N = 150 nodes on one bus for 20 s of plant time (minutes; not in the VM subset)",
    )
