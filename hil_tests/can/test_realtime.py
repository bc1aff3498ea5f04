"""The shipped real-rate configs (made by `ppc tune`) on the bus in real time.

Plant and nodes each tick on their own monotonic clock (no lock-step), as on vehicles. The
assertions are the guarantees, not timings: gaps within (Delta_col, Delta_con) and every true
gap inside its funnel, whatever the scheduling jitter of this machine.
"""

from __future__ import annotations

import uuid

import numpy as np
import pytest
from can_hil import assert_gaps_within, config_path, funnel_margins

from bridges.can.bus import open_bus
from bridges.can.node import CanNode
from bridges.can.plant import CanPlant
from bridges.can.recording import read_states
from ppc_embedded import Status, load_config


@pytest.mark.parametrize(
    ("name", "seconds"),
    [
        ("paper_pf_100hz.yaml", 12.0),  # Sec. V-A at 100 Hz, |u| <= 30 kN: first 12 s
        ("ir_robots_50hz.yaml", 10.0),  # Sec. VI at 50 Hz, 1 cm IR noise, |v| <= 0.5 m/s
    ],
)
def test_tuned_config_holds_in_real_time(name, seconds, tmp_path, request):
    config = load_config(config_path(name))
    interface = request.config.getoption("--can-interface")
    shared = request.config.getoption("--can-channel")
    prefix = f"ppc-rt-{uuid.uuid4().hex[:8]}"
    n = config.vehicles

    def channel(i: int) -> str:
        return shared or f"{prefix}-{i}"

    plant_buses = (
        [open_bus(interface, shared)]
        if shared
        else [open_bus(interface, channel(i)) for i in range(1, n + 1)]
    )
    node_buses = [open_bus(interface, channel(i)) for i in range(1, n + 1)]
    states = tmp_path / "states.csv"
    plant = CanPlant(config, plant_buses, lockstep=False, states_csv=states, record_every=2)
    nodes = [CanNode(config, i, node_buses[i - 1], lockstep=False) for i in range(1, n + 1)]
    try:
        for node in nodes:
            node.start()
        plant.run(seconds)
    finally:
        for node in nodes:
            node.stop()
        plant.close()
        for bus in (*node_buses, *plant_buses):
            bus.shutdown()
    s = read_states(states)
    assert s["t"][-1] >= seconds - 2.0 / config.rate_hz
    assert_gaps_within(config, s["gap"])
    engaged = s["t"] > 0.5  # allow the nodes' first ticks to find the first sensor frames
    margins = funnel_margins(config, s["t"][engaged], s["gap"][engaged])
    assert margins.min() > 0.0, f"funnel left in real time: min margin {margins.min():.3f}"
    flags = s["flags"][engaged]
    flags = flags[flags >= 0].astype(int)
    assert not np.any(flags & int(Status.FUNNEL_VIOLATION))
