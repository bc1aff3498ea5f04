"""One CSV layout for a platoon run, written by ``ppc simulate`` and by the bus plants.

Columns: ``t``, ``p0..pN``, ``v0..vN`` (index 0 = leader), then per follower ``gap1..gapN``,
``u1..uN`` (the applied command: N or m/s), ``flags1..flagsN`` (Status bits; -1 = unknown),
and optionally more per-follower groups (the CAN plant adds ``margin`` and ``state``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ppc_embedded.config import PlatoonConfig

__all__ = ["column_names", "read_run", "result_from_run"]

PER_FOLLOWER = ("gap", "u", "flags")


def column_names(vehicles: int, extra: tuple[str, ...] = ()) -> list[str]:
    names = ["t"] + [f"p{i}" for i in range(vehicles + 1)] + [f"v{i}" for i in range(vehicles + 1)]
    for prefix in (*PER_FOLLOWER, *extra):
        names += [f"{prefix}{i}" for i in range(1, vehicles + 1)]
    return names


def read_run(path: str | Path) -> dict[str, np.ndarray]:
    """``{"t": (T,), "p": (T, N+1), "v": (T, N+1), "gap": (T, N), "u", "flags", ...}``."""
    with Path(path).open(encoding="utf-8") as handle:
        header = handle.readline().strip().split(",")
        data = np.loadtxt(handle, delimiter=",", ndmin=2)
    out: dict[str, np.ndarray] = {"t": data[:, 0]}
    prefixes = dict.fromkeys(name.rstrip("0123456789") for name in header[1:])
    for prefix in prefixes:
        index = [n for n, name in enumerate(header) if name.rstrip("0123456789") == prefix]
        out[prefix] = data[:, index]
    return out


def result_from_run(config: PlatoonConfig, run: dict[str, np.ndarray], t_s: float = 10.0):
    """A :class:`~ppc_embedded.sim.engine.SimulationResult` of a recorded run (bus or sim):
    the metrics are computed from the recorded samples, so plots and summaries work on it."""
    from ppc_embedded.sim.engine import SimulationResult
    from ppc_embedded.sim.metrics import Tracker
    from ppc_embedded.sim.scenario import simulation_spec

    if run["p"].shape[1] != config.vehicles + 1:
        raise ValueError(
            f"the run has {run['p'].shape[1] - 1} followers, the config {config.vehicles}"
        )
    t = run["t"]
    flags = np.where(run["flags"] < 0, 0, run["flags"]).astype(np.int64)
    tracker = Tracker(config, t_s, float(t[-1]) if len(t) else math.inf)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    tracker.update(t, dt, run["p"], run["v"], run["u"], flags)
    return SimulationResult(
        config=config,
        spec=simulation_spec(config),
        t=t,
        positions=run["p"],
        speeds=run["v"],
        outputs=run["u"],
        flags=flags,
        metrics=tracker.metrics(),
        integrator="recorded",
        backend="recording",
    )
