"""Fixtures of the real-autopilot suite: SITL platoons and MAVLink nodes, always stopped.

Every test here is marked ``sitl`` (``python3 tasks.py sitl`` runs them; ``tasks.py test``
leaves them out). Each test that boots SITL holds ``flock /tmp/ppc-sitl.lock`` while it runs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from sitl_harness import SitlPlatoon, sitl_lock, sitl_or_skip

from bridges.mavlink.node import MavlinkNode, NodeOptions, TickRecord
from ppc_embedded import PlatoonConfig

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.sitl)


@pytest.fixture(scope="session")
def sitl_binary() -> Path:
    """The SITL binary (skip, or fail under CI, without one)."""
    return sitl_or_skip()


@pytest.fixture
def sitl_slot() -> Iterator[None]:
    """The SITL lock, held for one test (others get a slot between tests)."""
    with sitl_lock():
        yield


@pytest.fixture
def sitl_factory(
    sitl_binary: Path, sitl_slot: None, tmp_path: Path
) -> Iterator[Callable[..., SitlPlatoon]]:
    """``make(followers, start=True, **options)``: a :class:`SitlPlatoon`, started unless
    ``start=False`` (to connect nodes before the autopilots power up); stopped at teardown,
    before the test's SITL lock is released."""
    created: list[SitlPlatoon] = []

    def make(followers: int, *, start: bool = True, **options) -> SitlPlatoon:
        options.setdefault("workdir", tmp_path / f"platoon{len(created)}")
        options.setdefault("keep", True)  # tmp_path: pytest keeps the last runs' logs
        platoon = SitlPlatoon(sitl_binary, followers, **options)
        created.append(platoon)
        if start:
            platoon.start()
        return platoon

    yield make
    errors = []
    for platoon in created:
        try:
            platoon.stop()
        except Exception as exc:  # stop the others first
            errors.append(exc)
    if errors:
        raise errors[0]


class Nodes:
    """The nodes of one test (in this process, one thread pair each) and what they did."""

    def __init__(self) -> None:
        self.nodes: dict[int, MavlinkNode] = {}
        self.ticks: dict[int, list[TickRecord]] = {}

    def start(self, platoon: SitlPlatoon, config: PlatoonConfig, i: int, **options) -> MavlinkNode:
        """Follower i's node on ``platoon`` (its options over :meth:`SitlPlatoon.node_options`)."""
        ticks: list[TickRecord] = []
        node = MavlinkNode(
            config, NodeOptions(**{**platoon.node_options(i), **options}), on_tick=ticks.append
        )
        self.nodes[i], self.ticks[i] = node, ticks
        node.start()
        return node

    def stop(self) -> None:
        errors = []
        for node in self.nodes.values():
            try:
                node.stop()
            except Exception as exc:
                errors.append(exc)
        self.nodes.clear()
        if errors:
            raise errors[0]


@pytest.fixture
def nodes() -> Iterator[Nodes]:
    """Nodes started by the test; every one stopped at teardown (before the platoon)."""
    started = Nodes()
    yield started
    started.stop()
