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
from ppc_embedded.sim.layout import column_names

__all__ = [
    "complete_rows",
    "merge_runs",
    "pyarrow_modules",
    "read_run",
    "result_from_run",
    "write_run_file",
]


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


def merge_runs(runs: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One run from several partial ones on the same ticks (e.g. every node's ``--csv`` of a
    lock-step run): each value comes from the first run that has it (not NaN, flags >= 0)."""
    merged = {key: value.copy() for key, value in runs[0].items()}
    for other in runs[1:]:
        if other["t"].shape != merged["t"].shape or not np.allclose(other["t"], merged["t"]):
            raise ValueError("runs to merge must share their ticks (record them in lock-step)")
        for key, value in merged.items():
            if key == "t" or key not in other:
                continue
            missing = value < 0 if key in ("flags", "state") else np.isnan(value)
            value[missing] = other[key][missing]
    return merged


def complete_rows(run: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """The rows in which every follower's gap is known, and how many were dropped.

    A node's own log knows only its part of the platoon; the funnels are judged on rows that
    know every gap. ValueError names the followers that never have one.
    """
    known = np.isfinite(run["gap"])
    never = [i + 1 for i in np.flatnonzero(~known.any(axis=0))]
    if never:
        raise ValueError(
            f"no gap of follower(s) {', '.join(map(str, never))} in the run: give the logs of "
            "all the nodes (ppc plot CONFIG node1.csv node2.csv ...)"
        )
    rows = known.all(axis=1)
    return {key: value[rows] for key, value in run.items()}, int((~rows).sum())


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
    tracker = Tracker(
        config, t_s, float(t[-1]) if len(t) else math.inf, engaged_at=_engaged_at(run)
    )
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


def _engaged_at(run: dict[str, np.ndarray]) -> np.ndarray | None:
    """Per follower, the first sample whose controller had engaged (its funnel's t = 0): the
    first finite ``margin`` (bus recordings; NaN until the node engages), else None (t = 0)."""
    margin = run.get("margin")
    if margin is None:
        return None
    engaged = np.isfinite(margin)
    first = np.where(engaged.any(axis=0), engaged.argmax(axis=0), 0)
    return run["t"][first]
