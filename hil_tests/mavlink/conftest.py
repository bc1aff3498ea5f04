"""Fixtures of the MAVLink HIL suite: a plant and N nodes on loopback UDP, always stopped.

Ports are chosen by the OS (port 0); teardown stops every node and plant a test created.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from mavlink_hil import FAST_READY, GUIDED, HIL_CONFIG, Platoon

from bridges.mavlink.node import MavlinkNode, NodeOptions
from bridges.mavlink.plant import MavlinkRoverPlant
from ppc_embedded import PlatoonConfig, load_config


@pytest.fixture
def hil_config() -> PlatoonConfig:
    return load_config(HIL_CONFIG)


@pytest.fixture
def leader_csv(tmp_path: Path) -> Callable[[list[tuple[float, float]]], dict]:
    """A ``simulation.leader`` mapping for a piecewise-linear leader speed profile."""

    def make(rows: list[tuple[float, float]]) -> dict:
        path = tmp_path / f"leader_{len(list(tmp_path.iterdir()))}.csv"
        path.write_text("t,v\n" + "".join(f"{t},{v}\n" for t, v in rows))
        return {"profile": "csv", "path": str(path)}

    return make


@pytest.fixture
def platoon_factory() -> Iterator[Callable[..., Platoon]]:
    """``make(config, clock, node_options=..., **plant_kwargs)``; everything stops at teardown.

    The plant's autopilots are :data:`FAST_READY` unless ``params`` is given."""
    created: list[Platoon] = []

    def make(
        config: PlatoonConfig,
        clock: str = "lockstep",
        *,
        node_options: Callable[[int], dict] | None = None,
        **plant_kwargs,
    ) -> Platoon:
        platoon = Platoon(config, None, [])  # type: ignore[arg-type]
        plant_kwargs.setdefault("params", FAST_READY)
        plant = MavlinkRoverPlant(config, clock=clock, on_step=platoon.record, **plant_kwargs)
        platoon.plant = plant
        created.append(platoon)
        for i, url in enumerate(plant.urls, start=1):
            extra = {"arm": True, "set_mode": GUIDED, **(node_options(i) if node_options else {})}
            options = NodeOptions(vehicle=i, url=url, clock=clock, **extra)
            platoon.ticks[i] = []
            platoon.nodes.append(MavlinkNode(config, options, on_tick=platoon.ticks[i].append))
        return platoon

    yield make
    errors = []
    for platoon in created:
        for node in platoon.nodes:
            try:
                node.stop()
            except Exception as exc:  # report, but stop the others first
                errors.append(exc)
        if platoon.plant is not None:
            try:
                platoon.plant.stop()
            except Exception as exc:
                errors.append(exc)
    if errors:
        raise errors[0]
