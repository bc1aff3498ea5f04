"""Shared pieces of the CAN HIL tests: the Platoon under test and the paper's guarantees."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from bridges.can.node import CanNode
from bridges.can.plant import CanPlant
from bridges.can.recording import read_states
from ppc_embedded import PlatoonConfig
from ppc_embedded.law import funnel_margin, performance

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def config_path(name: str) -> Path:
    local = HERE / name
    return local if local.exists() else ROOT / "config" / name


@dataclass
class Platoon:
    """A plant and its nodes on the bus; :meth:`close` stops and closes everything."""

    config: PlatoonConfig
    plant: CanPlant
    nodes: dict[int, CanNode]
    open_node_bus: Callable[[int], can.BusABC]
    states_csv: Path
    buses: list[can.BusABC] = field(default_factory=list)

    def run(self, seconds: float, every_tick: Callable[[Platoon], None] | None = None) -> None:
        """Advance the lock-step plant by ``seconds`` of plant time (bounded loop)."""
        for _ in range(round(seconds * self.config.rate_hz)):
            self.plant.step()
            if every_tick is not None:
                every_tick(self)

    def stop_node(self, vehicle: int) -> None:
        node = self.nodes.pop(vehicle)
        node.stop()
        node.bus.shutdown()

    def start_node(self, vehicle: int, **kwargs: Any) -> CanNode:
        node = CanNode(self.config, vehicle, self.open_node_bus(vehicle), lockstep=True, **kwargs)
        node.start()
        self.nodes[vehicle] = node
        return node

    def states(self) -> dict[str, np.ndarray]:
        self.plant.close()
        return read_states(self.states_csv)

    def close(self) -> None:
        for vehicle in list(self.nodes):
            self.stop_node(vehicle)
        self.plant.close()
        for bus in self.buses:
            bus.shutdown()


def assert_gaps_within(config: PlatoonConfig, gaps: np.ndarray) -> None:
    """Assumption/guarantee of the paper: Delta_col < gap < Delta_con for all vehicles, always."""
    assert np.all(gaps > config.collision_gap), f"collision: min gap {gaps.min():.4f} m"
    assert np.all(gaps < config.connectivity_gap), f"connectivity lost: max {gaps.max():.4f} m"


def funnel_margins(config: PlatoonConfig, t: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """True-state funnel margins of every gap (1 centred, 0 on an edge), eq. (pp_inequalities)."""
    out = np.empty_like(gaps)
    for i, f in enumerate(config.funnels):
        rho = performance(t, 1.0, f.floor, f.decay, xp=np)
        out[:, i] = funnel_margin((gaps[:, i] - f.desired_gap) / rho, f.m_lower, f.m_upper, xp=np)
    return out
