"""The rover leader's speed for the simulator: its command profile through the rover's model.

On ArduPilot Rover SITL the leader is a rover too: the SITL test drives it with the set-points of
``config/ardupilot_rover_leader_command.csv`` and its speed overshoots them (1.29 m/s on a ramp
to 1 m/s, measured). The simulator's leader follows a speed profile exactly, so the config's
``simulation.leader`` is that command profile passed through the config's own
``simulation.vehicle`` (``models.speed_response``, without the follower's MAVLink dead time: the
test commands the leader directly). Rewrite it after changing either::

    PYTHONPATH=. python benchmarks/sitl_leader_profile.py config/ardupilot_rover_20hz.yaml
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from ppc_embedded import load_config
from ppc_embedded.sim.models import CsvLeader, speed_response
from ppc_embedded.sim.scenario import simulation_spec

STEP = 0.05  # s, the set-point rate of the harness (20 Hz)


def leader_speeds(config_path: Path, command_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t, speed) of the config's vehicle driven by the command profile at 20 Hz."""
    spec = simulation_spec(load_config(config_path))
    command = CsvLeader(command_path)
    t = np.arange(0.0, command.times[-1] + STEP / 2, STEP)
    vehicle = dataclasses.replace(spec.vehicle, dead_time=0.0)
    return t, speed_response(vehicle, t, np.array([command.speed(x) for x in t]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", type=Path)
    parser.add_argument(
        "--command", type=Path, default=Path("config/ardupilot_rover_leader_command.csv")
    )
    parser.add_argument("--out", type=Path, default=Path("config/ardupilot_rover_leader.csv"))
    args = parser.parse_args()
    t, v = leader_speeds(args.config, args.command)
    header = (
        "t,v\n"
        f"# The SITL leader's speed: {args.command.name} (its set-points) through the rover\n"
        f"# model of {args.config.name} (simulation.vehicle, no dead time); written by\n"
        f"# benchmarks/sitl_leader_profile.py. Peak {v.max():.3f} m/s.\n"
    )
    rows = "".join(f"{a:.2f},{b:.4f}\n" for a, b in zip(t, v, strict=True))
    args.out.write_text(header + rows)
    print(f"wrote {args.out}: {len(t)} rows, peak {v.max():.3f} m/s")


if __name__ == "__main__":
    main()
