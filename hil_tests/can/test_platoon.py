"""The paper's scenarios on the bus, in lock-step: nodes and plant talk only through CAN frames."""

from __future__ import annotations

import numpy as np
import pytest
from can_hil import assert_gaps_within, config_path, funnel_margins

from bridges.can.codec import NodeState
from ppc_embedded import Status
from ppc_embedded.cli import main

ENGAGED = int(NodeState.ENGAGED)


def assert_funnels_held(platoon, s) -> None:
    """Every true gap inside its funnel, and no node reported FUNNEL_VIOLATION."""
    config = platoon.config
    assert_gaps_within(config, s["gap"])
    margins = funnel_margins(config, s["t"], s["gap"])
    assert margins.min() > 0.0, f"funnel left: min true margin {margins.min():.3f}"
    flags = s["flags"][s["flags"] >= 0].astype(int)
    assert not np.any(flags & int(Status.FUNNEL_VIOLATION))
    assert np.all(s["state"][-1] == ENGAGED)


def test_paper_pf_n10_5khz(platoon):
    """Sec. V-A, PF, N = 10 at 5 kHz (the rate the paper's gains need), first 4 s of 120 s.

    4 s (20 000 lock-step ticks, about 30 s here) covers the leader's start and the funnels'
    first 40 % of decay; every vehicle's command of every tick must arrive (lock-step).
    """
    p = platoon("paper_pf.yaml", record_every=5)
    p.run(4.0)
    s = p.states()
    assert_funnels_held(p, s)
    assert p.plant.counters.commands == 10 * 20_000
    assert not p.plant.counters.missing and p.plant.counters.late == 0
    assert all(node.codec.rejected == 0 for node in p.nodes.values())


def test_paper_bd_n10_1khz(platoon):
    """Sec. V-A, BD, N = 10 at 1 kHz with front and rear range frames, first 8 s of 120 s."""
    p = platoon("paper_bd.yaml", record_every=2)
    p.run(8.0)
    s = p.states()
    assert_funnels_held(p, s)
    assert p.plant.counters.commands == 10 * 8_000


@pytest.mark.vcan
def test_robot_experiment(platoon, tmp_path):
    """Sec. VI: leader at 0.3 m/s, 4 robots, Delta* = 0.2 m, IR sensors (noise 2 mm, 1 mm
    quantisation, 2 % dropouts, 5-65 cm), the full 18 s at 50 Hz; kp = 0.02, see
    robots_hil.yaml. The bus is recorded (.blf) and parses back."""
    import can

    log = tmp_path / "robots.blf"
    p = platoon("robots_hil.yaml", bus_log=log)
    p.run(18.0)
    s = p.states()
    assert_funnels_held(p, s)
    assert np.all(s["gap"] > 0.05) and np.all(s["gap"] < 0.65)
    # dropouts show up as held inputs in the status frames, never as a timeout
    flags = s["flags"][s["flags"] >= 0].astype(int)
    assert np.any(flags & int(Status.INPUT_HELD))
    assert not np.any(flags & int(Status.INPUT_TIMEOUT))
    frames = list(can.BLFReader(str(log)))
    assert len(frames) > 900 * 4 * 2
    # the simulator's summary and plots work on the recording, and agree with it
    out = tmp_path / "plots"
    assert (
        main(["plot", str(config_path("robots_hil.yaml")), str(p.states_csv), "--out", str(out)])
        == 0
    )
    assert (out / "errors.png").stat().st_size > 1000
