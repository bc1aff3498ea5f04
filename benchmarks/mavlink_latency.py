"""MAVLink node latency and tick jitter over loopback UDP.

A scripted autopilot (GUIDED, armed, front gap 0.2 m) talks to a real :class:`MavlinkNode`:

* ``pipeline``: lock-step node; DISTANCE_SENSOR + SYSTEM_TIME(sync) sent, time until the
  set-point answering that sync arrives: parse, controller step, encode, both UDP hops;
* ``realtime``: real-time node; DISTANCE_SENSOR sent, time until the next set-point arrives,
  i.e. the pipeline plus the wait for the next tick (about half a period on average);
* ``jitter``: real-time node; lateness of each tick behind its absolute deadline.

Run: ``PYTHONPATH=. python benchmarks/mavlink_latency.py [--config C] [--samples N]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridges.mavlink.link import Link
from bridges.mavlink.node import MavlinkNode, NodeOptions
from ppc_embedded import PlatoonConfig, load_config

ROOT = Path(__file__).resolve().parents[1]
GUIDED = 15


def _percentiles(samples: list[float]) -> dict[str, float]:
    ordered = sorted(samples)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return {
        "n": len(ordered),
        "median_ms": 1e3 * statistics.median(ordered),
        "p99_ms": 1e3 * p99,
        "max_ms": 1e3 * ordered[-1],
    }


class _Autopilot:
    """A scripted ArduPilot: heartbeat in GUIDED, armed; front DISTANCE_SENSOR on demand."""

    def __init__(self) -> None:
        self.link = Link("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.url = f"udpout:127.0.0.1:{self.link.local_port}"

    def heartbeat(self) -> None:
        self.link.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GROUND_ROVER,
                mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                GUIDED,
                mavlink.MAV_STATE_ACTIVE,
                3,
            )
        )

    def distance(self, ms: int) -> None:
        self.link.send(mavlink.MAVLink_distance_sensor_message(ms, 5, 65, 20, 2, 0, 0, 0))

    def setpoint(self, timeout: float, after_ms: int = -1) -> float | None:
        """Wait for a set-point (stamped > ``after_ms``); its arrival time, or None."""
        end = time.perf_counter() + timeout
        while time.perf_counter() < end:
            self.link.wait(end - time.perf_counter())
            for msg in self.link.receive():
                if (
                    msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                    and msg.time_boot_ms > after_ms
                ):
                    return time.perf_counter()
        return None

    def close(self) -> None:
        self.link.close()


def _connect(config: PlatoonConfig, clock: str, on_tick=None) -> tuple[_Autopilot, MavlinkNode]:
    autopilot = _Autopilot()
    node = MavlinkNode(
        config, NodeOptions(vehicle=1, url=autopilot.url, clock=clock), on_tick=on_tick
    )
    node.start()
    end = time.monotonic() + 10.0
    while node.target_system is None and time.monotonic() < end:  # node heartbeats first
        autopilot.link.wait(0.05)
        list(autopilot.link.receive())
        autopilot.heartbeat()
    return autopilot, node


def pipeline(config: PlatoonConfig, samples: int) -> dict[str, float]:
    autopilot, node = _connect(config, "lockstep")
    latencies = []
    try:
        period_ms = 1000.0 / config.rate_hz
        for k in range(samples + 20):
            ms = round(k * period_ms)
            if k % 50 == 0:
                autopilot.heartbeat()
            sent = time.perf_counter()
            autopilot.distance(ms)
            autopilot.link.send(mavlink.MAVLink_system_time_message(0, ms))
            arrived = autopilot.setpoint(1.0, after_ms=ms - 1)
            if arrived is not None and k >= 20:  # first ticks: engagement
                latencies.append(arrived - sent)
        assert node.state == "active", node.state
    finally:
        node.stop()
        autopilot.close()
    return _percentiles(latencies)


def realtime(config: PlatoonConfig, samples: int) -> tuple[dict[str, float], dict[str, float]]:
    lateness: list[float] = []
    holder: dict[str, MavlinkNode] = {}

    def on_tick(record) -> None:
        node = holder.get("node")  # None during the first ticks, while connecting
        if node is None:
            return
        ticker = node.driver.ticker
        lateness.append(time.monotonic() - (ticker.t0 + record.t))

    autopilot, node = _connect(config, "realtime", on_tick)
    holder["node"] = node
    latencies = []
    try:
        period = 1.0 / config.rate_hz
        for k in range(samples):
            if k % 20 == 0:
                autopilot.heartbeat()
            time.sleep(period * ((k * 0.37) % 1.0))  # sample at every phase of the tick grid
            sent = time.perf_counter()
            autopilot.distance(k)
            list(autopilot.link.receive())  # drop set-points sent before this sample
            arrived = autopilot.setpoint(2 * period)
            if arrived is not None:
                latencies.append(arrived - sent)
        overruns = node.driver.overruns
    finally:
        node.stop()
        autopilot.close()
    jitter = _percentiles(lateness[50:])
    jitter["overruns"] = overruns
    return _percentiles(latencies), jitter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "config" / "ir_robots.yaml"))
    parser.add_argument("--samples", type=int, default=1000)
    args = parser.parse_args()
    config = load_config(args.config)
    result = {"rate_hz": config.rate_hz, "pipeline": pipeline(config, args.samples)}
    result["realtime"], result["jitter"] = realtime(config, args.samples)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
