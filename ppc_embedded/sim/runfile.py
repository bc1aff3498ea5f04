"""One layout for a platoon run, written by ``ppc simulate`` and by the bus plants.

Columns: ``t``, ``p0..pN``, ``v0..vN`` (index 0 = leader), then per follower ``gap1..gapN``,
``u1..uN`` (the applied command: N or m/s), ``flags1..flagsN`` (Status bits; -1 = unknown),
and optionally more per-follower groups (the CAN plant adds ``margin`` and ``state``).

Three containers, told apart by the file's suffix:

* ``.npz`` (``ppc simulate``'s default; compressed): arrays ``t`` and ``leader_position``
  (float64), ``gaps``, ``speeds``, ``outputs`` (float32, (T, N) or (T, N+1) for speeds) and
  ``flags`` (int32). Positions are rebuilt as ``p_i = p_0 - sum_{j<=i} gap_j``; float32 keeps
  a gap to 1e-6 relative, far below any sensor. Older NPZ runs with ``positions`` also load.
* ``.parquet`` (needs pyarrow): one float64 column per CSV column.
* ``.csv``: a header row with the column names, one row per sample.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ppc_embedded.config import ConfigError, PlatoonConfig

__all__ = ["column_names", "pyarrow_modules", "read_run", "result_from_run", "write_run_file"]

PER_FOLLOWER = ("gap", "u", "flags")


def column_names(vehicles: int, extra: tuple[str, ...] = ()) -> list[str]:
    names = ["t"] + [f"p{i}" for i in range(vehicles + 1)] + [f"v{i}" for i in range(vehicles + 1)]
    for prefix in (*PER_FOLLOWER, *extra):
        names += [f"{prefix}{i}" for i in range(1, vehicles + 1)]
    return names


def write_run_file(
    path: Path, t: np.ndarray, positions: np.ndarray, speeds: np.ndarray, outputs, flags
) -> Path:
    """Write a run in the container of ``path``'s suffix (``.npz``, ``.parquet``, ``.csv``)."""
    gaps = positions[:, :-1] - positions[:, 1:]
    if path.suffix == ".npz":
        np.savez_compressed(
            path,
            t=t,
            leader_position=positions[:, 0],
            gaps=gaps.astype(np.float32),
            speeds=speeds.astype(np.float32),
            outputs=outputs.astype(np.float32),
            flags=flags.astype(np.int32),
        )
        return path
    columns = np.hstack([t[:, None], positions, speeds, gaps, outputs, flags])
    names = column_names(outputs.shape[1])
    if path.suffix == ".parquet":
        pa, parquet = pyarrow_modules()
        table = pa.table({name: columns[:, k] for k, name in enumerate(names)})
        parquet.write_table(table, path, compression="zstd")
        return path
    np.savetxt(path, columns, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
    return path


def pyarrow_modules():
    try:
        import pyarrow as pa
        import pyarrow.parquet as parquet
    except ImportError:
        raise ConfigError(
            "Parquet needs pyarrow: pip install 'ppc-embedded[campaign]' (or use npz/csv)"
        ) from None
    return pa, parquet


def read_run(path: str | Path) -> dict[str, np.ndarray]:
    """``{"t": (T,), "p": (T, N+1), "v": (T, N+1), "gap": (T, N), "u", "flags", ...}``."""
    path = Path(path)
    if path.suffix == ".npz":
        return _read_npz(path)
    if path.suffix == ".parquet":
        _, parquet = pyarrow_modules()
        table = parquet.read_table(path)
        header = table.column_names
        data = np.column_stack([table.column(name).to_numpy() for name in header])
        return _split_columns(header, np.atleast_2d(data))
    with path.open(encoding="utf-8") as handle:
        header = handle.readline().strip().split(",")
        data = np.loadtxt(handle, delimiter=",", ndmin=2)
    return _split_columns(header, data)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as npz:
        data = {key: npz[key] for key in npz.files}
    if "positions" in data:  # the layout before the compact one
        p = data["positions"]
        gaps = p[:, :-1] - p[:, 1:]
    else:
        gaps = data["gaps"].astype(float)
        p0 = data["leader_position"]
        p = np.column_stack([p0, p0[:, None] - np.cumsum(gaps, axis=1)])
    return {
        "t": data["t"],
        "p": p,
        "v": data["speeds"].astype(float),
        "gap": gaps,
        "u": data["outputs"].astype(float),
        "flags": data["flags"].astype(np.int64),
    }


def _split_columns(header: list[str], data: np.ndarray) -> dict[str, np.ndarray]:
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
