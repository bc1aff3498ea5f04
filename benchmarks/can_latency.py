"""CAN node timing on python-can's ``virtual`` bus (in-process): prints the figures.

Measured twice in one run: first as a plain process, then with the real-time options of
``ppc node can`` (``--realtime PRIO``: SCHED_FIFO; ``--cpu N``: affinity; the garbage collector
frozen after start-up and kept out of the tick by :class:`bridges.service.NodeService`).

1. latency: last sensor frame in (the ``PlantSync`` of a lock-step tick, right after the range and
   speed frames) to the command frame out, median, p99 and max, one node of the paper's PF config;
2. tick timing of a real-time node at 100 Hz: lateness of each tick's start after its deadline
   (p50, p99, max, from the driver), the deviation of the command frames' inter-arrival times
   from 10 ms (p50, p99, max) and the node's overruns;
3. capacity (plain process only): the most nodes one process serves at 100 Hz in real time (fed
   with range and speed frames at 100 Hz by a thread of the same process) with >= 99 % of the
   deadlines met. A deadline is met when that tick's command is out before the next deadline;
   a tick that ran late (a catch-up) or a deadline the driver skipped is a missed deadline.

    python benchmarks/can_latency.py [--samples 2000] [--seconds 5] [--realtime 50] [--cpu N]

Targets on an idle core: p99 tick jitter < 0.5 ms, max < 2 ms, p99 latency < 0.5 ms. Timing on a
shared machine is noisy: run it a few times and quote the median run.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import os
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bridges.can.codec import Codec, Command, FrontRange, PlantSync, Speed
from bridges.can.node import CanNode
from bridges.runtime import Ticker
from bridges.service import NodeService, apply_realtime
from ppc_embedded import PlatoonConfig, load_config

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper_pf.yaml"
_channels = itertools.count()


def channel() -> str:
    return f"ppc-bench-{next(_channels)}"


def latency(config: PlatoonConfig, samples: int, service: NodeService | None = None) -> np.ndarray:
    """Seconds from sending PlantSync(k) to receiving Command(k), lock-step."""
    name = channel()
    plant_bus = can.Bus(interface="virtual", channel=name)
    node_bus = can.Bus(interface="virtual", channel=name)
    node = CanNode(config, 1, node_bus, lockstep=True, service=service)
    codec = Codec()
    node.start()
    out = []
    try:
        for k in range(samples):
            plant_bus.send(codec.encode(FrontRange(1, 4.0 + 1e-4 * (k % 7))))
            plant_bus.send(codec.encode(Speed(1, 1.0)))
            sync = codec.encode(PlantSync(k, True))
            start = time.perf_counter()
            plant_bus.send(sync)
            while True:
                msg = plant_bus.recv(5.0)
                if msg is None:
                    raise RuntimeError("node did not answer")
                frame = codec.decode(msg)
                if isinstance(frame, Command) and frame.tick == k & 0xFFFF:
                    out.append(time.perf_counter() - start)
                    break
    finally:
        node.stop()
        node_bus.shutdown()
        plant_bus.shutdown()
    return np.array(out)


class Feeder:
    """A thread sending FrontRange + Speed of vehicle i on ``buses[i-1]`` at ``rate_hz``."""

    def __init__(self, buses: list[can.BusABC], rate_hz: float) -> None:
        self.buses, self.rate_hz = buses, rate_hz
        self.codec = Codec()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        ticker = Ticker(self.rate_hz, sleep=self.stop.wait)
        while not self.stop.is_set():
            ticker.wait()
            for i, bus in enumerate(self.buses, start=1):
                bus.send(self.codec.encode(FrontRange(i, 4.0)))
                bus.send(self.codec.encode(Speed(i, 1.0)))

    def __enter__(self) -> Feeder:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()


class Deadlines:
    """Wraps a node's tick: counts the ticks whose command was out before the next deadline."""

    def __init__(self, node: CanNode) -> None:
        self.driver = node.driver
        self.tick = node.driver.on_tick
        self.period = 1.0 / node.driver.rate_hz
        self.met = 0
        self.lateness: list[float] = []  # start of each tick after its deadline [s]
        node.driver.on_tick = self

    def __call__(self, k: int, t: float) -> None:
        driver = self.driver
        self.lateness.append(driver.lateness)
        self.tick(k, t)
        if driver.clock() - driver.ticker.deadline(k) < self.period:
            self.met += 1


def realtime(
    config: PlatoonConfig, seconds: float, service: bool = False
) -> tuple[list[float], int, int, int, list[float]]:
    """Run all of config's vehicles as real-time nodes on separate virtual buses for ``seconds``.

    Returns the inter-arrival times of vehicle 1's commands, the deadlines the drivers skipped,
    the deadlines due and those met (the tick's command out before the next deadline; a
    skipped deadline or a late catch-up tick is missed), and the lateness of vehicle 1's ticks
    [s]. ``service``: each node reports its ticks to a :class:`NodeService`
    (GC kept out of the tick).
    """
    n = config.vehicles
    names = [channel() for _ in range(n)]
    node_buses = [can.Bus(interface="virtual", channel=name) for name in names]
    feed_buses = [can.Bus(interface="virtual", channel=name) for name in names]
    arrivals: list[float] = []
    period = 1.0 / config.rate_hz
    nodes = [
        CanNode(config, i, node_buses[i - 1], service=NodeService(period) if service else None)
        for i in range(1, n + 1)
    ]
    deadlines = [Deadlines(node) for node in nodes]
    probe = can.Notifier(  # vehicle 1's commands, time-stamped on arrival
        feed_buses[0], [lambda msg: arrivals.append(time.perf_counter())], timeout=0.1
    )
    feed_buses[0].set_filters([Codec().acceptance_filter(Command, 1)])
    try:
        with Feeder(feed_buses, config.rate_hz):
            for node in nodes:
                node.start()
            time.sleep(seconds)
            for node in nodes:
                node.driver.stop()
            met = sum(d.met for d in deadlines)
            # every deadline up to each node's last tick, the skipped ones included
            due = sum(node.driver.ticker.tick + 1 for node in nodes)
            overruns = sum(node.driver.overruns for node in nodes)
    finally:
        probe.stop()
        for node in nodes:
            node.stop()
        for bus in node_buses + feed_buses:
            bus.shutdown()
    return list(np.diff(arrivals)), overruns, due, met, deadlines[0].lateness


def percentiles(values_us: np.ndarray) -> str:
    return (
        f"p50 {np.median(values_us):.0f} us, p99 {np.percentile(values_us, 99):.0f} us, "
        f"max {values_us.max():.0f} us"
    )


def measure(base: PlatoonConfig, args: argparse.Namespace, options: bool) -> None:
    """Latency and 100 Hz tick timing of one node; ``options``: as a real-time node runs."""
    service = NodeService(1.0 / base.rate_hz) if options else None
    lat = latency(base, args.samples, service) * 1e6
    print(
        f"  latency sensor-in -> command-out (lock-step, virtual bus, {len(lat)} samples): "
        + percentiles(lat)
    )
    one = base.replace("platoon", vehicles=1, rate_hz=100.0)
    gaps, overruns, due, met, lateness = realtime(one, args.seconds, service=options)
    late = np.array(lateness[1:]) * 1e6  # the first tick is due at start
    jitter = np.abs(np.array(gaps) - 0.01) * 1e6
    print(f"  tick lateness at 100 Hz (1 node, {len(late)} ticks): " + percentiles(late))
    print(
        f"  command inter-arrival jitter at 100 Hz ({len(gaps)} intervals): "
        + percentiles(jitter)
        + f"; deadlines met {met} of {due}, skipped {overruns}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--realtime", type=int, default=50, help="SCHED_FIFO priority")
    parser.add_argument(
        "--cpu", type=int, default=max(os.sched_getaffinity(0)), help="CPU to pin to"
    )
    parser.add_argument("--no-capacity", action="store_true", help="skip the capacity search")
    args = parser.parse_args()
    base = load_config(CONFIG)
    print(f"plain process ({os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}):")
    measure(base, args, options=False)
    if not args.no_capacity:
        capacity(base, args.seconds)

    applied = apply_realtime(args.realtime, args.cpu)  # the threads started from now inherit it
    gc.collect()
    gc.freeze()
    gc.disable()
    print(
        f"with --realtime {args.realtime} --cpu {args.cpu} and the GC frozen "
        f"({'applied' if applied else 'NOT all applied: see the warning'}; load average "
        f"{os.getloadavg()[0]:.2f}):"
    )
    measure(base, args, options=True)
    return 0


def capacity(base: PlatoonConfig, seconds: float) -> None:
    """The most nodes one process runs at 100 Hz with >= 99 % of the deadlines met."""
    best = 0
    for n in (1, 5, 10, 20, 40, 60, 80, 120):
        config = base.replace("platoon", vehicles=n, rate_hz=100.0)
        _, skipped, due, met, _ = realtime(config, min(seconds, 3.0))
        print(
            f"  {n:4d} nodes at 100 Hz: deadlines met {met / due:.1%}, missed {due - met} of "
            f"{due} (skipped by the drivers {skipped})"
        )
        if met < 0.99 * due:  # more than 1 % of the deadlines missed (the machine is shared)
            break
        best = n
    print(f"  capacity: {best} nodes at 100 Hz with >= 99 % of their deadlines met, one process")


if __name__ == "__main__":
    sys.exit(main())
