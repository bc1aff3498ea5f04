"""Helpers of the MAVLink HIL suite: the recorded platoon, its checks, bounded waits.

Ports are chosen by the OS (port 0). Every wait is bounded and polls a condition; nothing
asserts on elapsed time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from bridges.mavlink.autopilot import RoverParams
from bridges.mavlink.node import MavlinkNode, TickRecord
from bridges.mavlink.plant import MavlinkRoverPlant
from ppc_embedded import PlatoonConfig

HERE = Path(__file__).resolve().parent
HIL_CONFIG = HERE.parents[1] / "config" / "ir_robots_50hz.yaml"  # made by `ppc tune`
GUIDED = 15
#: The robots' autopilots for the 50 Hz config: past their start-up period (arming and GUIDED
#: accepted at once) and streaming at 50 Hz. The emulation's defaults are ArduPilot SITL's
#: (start-up period, 20 ms denied): test_mavlink_startup.py runs the node against those.
FAST_READY = RoverParams(wp_speed=0.5, init_time=0.0, position_time=0.0, min_interval=0.02)


@dataclass
class StepRecord:
    t: float
    gaps: np.ndarray
    v: np.ndarray  # leader first
    headings: np.ndarray


@dataclass
class Platoon:
    """A running plant with its nodes, and what both recorded."""

    config: PlatoonConfig
    plant: MavlinkRoverPlant
    nodes: list[MavlinkNode]
    steps: list[StepRecord] = field(default_factory=list)
    ticks: dict[int, list[TickRecord]] = field(default_factory=dict)
    hooks: list[Callable[[MavlinkRoverPlant], None]] = field(default_factory=list)

    def record(self, plant: MavlinkRoverPlant) -> None:
        for hook in self.hooks:
            hook(plant)
        p = plant.plant
        headings = np.array([ap.heading for ap in plant.autopilots])
        self.steps.append(StepRecord(p.t, p.gaps.copy(), p.v.copy(), headings))

    def after_leader_start(self) -> list[StepRecord]:
        start = self.plant.leader_started
        assert start is not None, "the leader never started: rovers not armed in GUIDED"
        return [s for s in self.steps if s.t >= start]

    def assert_paper_guarantees(self) -> None:
        """Gaps in [Delta_col, Delta_con] all along, and inside each funnel once engaged."""
        config = self.config
        assert self.steps, "the plant never stepped"
        gaps = np.array([s.gaps for s in self.steps])
        assert gaps.min() > config.collision_gap, f"collision: min gap {gaps.min():.3f} m"
        assert gaps.max() < config.connectivity_gap, f"connectivity: max gap {gaps.max():.3f} m"
        for node in self.nodes:
            i = node.options.vehicle
            assert node.engaged_at is not None, f"node {i} never engaged"
            funnel = config.funnel(i)
            for step in self.steps:
                if step.t >= node.engaged_at:
                    gap = step.gaps[i - 1]
                    assert funnel.contains(gap, step.t - node.engaged_at), (
                        f"vehicle {i}: true gap {gap:.3f} m outside its funnel at t={step.t:.2f}"
                    )
            active = [r for r in self.ticks[i] if r.state == "active"]
            assert active, f"node {i} was never active"
            assert all(r.margin > 0 for r in active), f"node {i}: measured gap left the funnel"
            assert not any(r.state == "fault" for r in self.ticks[i]), f"node {i}: {node.reports}"


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``condition`` (bounded); fail with ``what`` if it never holds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return
        time.sleep(0.02)
    pytest.fail(f"timed out waiting for: {what}")


def run_lockstep(platoon: Platoon, duration: float, wall_timeout: float = 120.0) -> None:
    """Start nodes and plant, run ``duration`` s of plant time, wait for the plant to end."""
    for node in platoon.nodes:
        node.start()
    platoon.plant.start(duration)
    assert platoon.plant.join(wall_timeout), "the lock-step plant did not finish"
    platoon.plant.stop()  # re-raises an error of the plant thread
    for node in platoon.nodes:
        assert node.running, f"node {node.options.vehicle} died"
