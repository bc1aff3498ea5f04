"""``ppc compare``: E_ts and E_ss against N for PPC-PF, PPC-BD and linear PF/BD (Section V-B).

PPC uses the comparative-study settings of the paper: the Section V-A gains, ``rho_inf =
0.5 sigma_min(S) / sqrt(N)`` and convergence ``exp(-2 t)`` for rho_p and rho_v. The linear
baselines are :mod:`ppc_embedded.sim.baseline` with the gains tuned once at N = 10
(``--tune-baseline`` repeats that search). Everything runs in the sampled-data mode at
``--rate`` on the same vehicles (seeded), in parallel over the machine's cores.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ppc_embedded.config import PlatoonConfig, load_config
from ppc_embedded.sim.baseline import LINEAR_GAINS, LinearBaseline
from ppc_embedded.sim.engine import simulate

__all__ = ["add_arguments", "comparison_config", "run", "run_case", "sigma_min_s"]

DEFAULT_N = (10, 25, 50, 75, 100, 150)
PAPER_GAINS = {"pf": (0.1, 100.0), "bd": (10.0, 1000.0)}  # Section V-A
METHODS = ("ppc", "linear")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "config",
        nargs="?",
        default="config/paper_pf.yaml",
        help="the scenario (vehicles, leader) to compare on",
    )
    parser.add_argument("--vehicles", type=int, nargs="+", default=list(DEFAULT_N))
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    parser.add_argument("--duration", type=float, default=120.0, help="T [s]")
    parser.add_argument("--t-s", type=float, default=10.0, help="transient period t_s [s]")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=Path("out/compare"))
    parser.add_argument(
        "--tune-baseline",
        action="store_true",
        help="grid-search the linear gains at N = 10 and print them",
    )


def sigma_min_s(n: int) -> float:
    """Smallest singular value of S (s_ii = 1, s_{i+1,i} = -1), eq. (error_vector)."""
    s = np.eye(n) - np.eye(n, k=-1)
    return float(np.linalg.svd(s, compute_uv=False).min())


def comparison_config(
    base: PlatoonConfig, n: int, architecture: str, rate: float, duration: float, seed: int
) -> PlatoonConfig:
    """The Section V-B PPC settings for N followers (also the scenario of the baselines)."""
    kp, kv = PAPER_GAINS[architecture]
    config = base.replace(vehicles=n, architecture=architecture, rate_hz=rate)
    config = config.replace("funnel", rho_inf=0.5 * sigma_min_s(n) / np.sqrt(n), decay=2.0)
    config = config.replace("velocity_funnel", decay=2.0)
    config = config.replace("gains", kp=kp, kv=kv)
    return config.replace("simulation", duration=duration, seed=seed, initial={})


def run_case(case: tuple) -> dict:
    """One (method, architecture, N) run; module-level so that it pickles for the pool."""
    source, method, architecture, n, rate, duration, t_s, seed, gains = case
    config = comparison_config(load_config(source), n, architecture, rate, duration, seed)
    factory = None
    kp, kv = gains or (LINEAR_GAINS if method == "linear" else PAPER_GAINS)[architecture]
    if method == "linear":

        def factory(cfg, plant):
            return LinearBaseline(cfg, plant, kp, kv, seed=seed)

    started = time.perf_counter()
    result = simulate(config, t_s=t_s, controllers=factory, record_hz=10.0)
    m = result.metrics
    return {
        "method": method,
        "architecture": architecture,
        "N": n,
        "E_ts": m.e_ts,
        "E_ss": m.e_ss,
        "funnels_held": bool(m.funnel_held.all()),
        "gaps_within_limits": bool(
            m.min_gap.min() > config.collision_gap and m.max_gap.max() < config.connectivity_gap
        ),
        "max_abs_u": float(m.max_abs_output.max()),
        "rho_inf": config.funnels[0].rho_inf,
        "kp": kp,
        "kv": kv,
        "wall_s": time.perf_counter() - started,
    }


def run(args: argparse.Namespace) -> int:
    if args.tune_baseline:
        return tune_baseline(args)
    cases = [
        (args.config, method, arch, n, args.rate, args.duration, args.t_s, args.seed, None)
        for method, arch, n in itertools.product(METHODS, ("pf", "bd"), args.vehicles)
    ]
    rows = _run_all(cases, args.jobs)
    args.out.mkdir(parents=True, exist_ok=True)
    _write_csv(rows, args.out / "compare.csv")
    print(format_table(rows, args))
    plot(rows, args.out / "compare.png")
    print(f"wrote {args.out / 'compare.csv'}, {args.out / 'compare.png'}")
    return 0


def _run_all(cases: list[tuple], jobs: int) -> list[dict]:
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        for row in pool.map(run_case, cases):
            print(
                f"  {row['method']:6s} {row['architecture']} N={row['N']:<4d} "
                f"E_ts={row['E_ts']:.4g} E_ss={row['E_ss']:.4g} "
                f"{_verdict(row)} "
                f"({row['wall_s']:.0f} s)",
                flush=True,
            )
            rows.append(row)
    return rows


def _verdict(row: dict) -> str:
    if row["method"] == "ppc":
        return "funnels held" if row["funnels_held"] else "funnel LOST"
    return "gaps within limits" if row["gaps_within_limits"] else "gap limits violated"


def format_table(rows: list[dict], args: argparse.Namespace) -> str:
    lines = [
        f"E_ts (0..{args.t_s:g} s) and E_ss ({args.t_s:g}..{args.duration:g} s), eqs. metric, "
        f"metric2; sampled at {args.rate:g} Hz; '*' = PPC funnel lost",
        f"{'N':>5s} " + " ".join(f"{m + '-' + a:>22s}" for m in METHODS for a in ("pf", "bd")),
    ]
    table = {(r["method"], r["architecture"], r["N"]): r for r in rows}
    for n in sorted({r["N"] for r in rows}):
        cells = []
        for m in METHODS:
            for a in ("pf", "bd"):
                r = table[(m, a, n)]
                mark = "*" if m == "ppc" and not r["funnels_held"] else " "
                cells.append(f"{r['E_ts']:10.3g} /{r['E_ss']:9.3g}{mark}")
        lines.append(f"{n:5d} " + " ".join(cells))
    return "\n".join(lines)


def _write_csv(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def plot(rows: list[dict], path: Path) -> None:
    """Four panels like the paper's comparison figure: E_ts and E_ss, PF and BD, against N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    for col, arch in enumerate(("pf", "bd")):
        for row_index, metric in enumerate(("E_ts", "E_ss")):
            ax = axes[row_index][col]
            for method, style in (("ppc", "o-"), ("linear", "s--")):
                data = sorted(
                    (r for r in rows if r["method"] == method and r["architecture"] == arch),
                    key=lambda r: r["N"],
                )
                n = [r["N"] for r in data]
                ax.semilogy(n, [r[metric] for r in data], style, label=f"{method} {arch.upper()}")
                lost = [r for r in data if method == "ppc" and not r["funnels_held"]]
                if lost:
                    ax.semilogy(
                        [r["N"] for r in lost],
                        [r[metric] for r in lost],
                        "rx",
                        ms=10,
                        label="PPC funnel lost",
                    )
            ax.set(
                xlabel="N",
                ylabel=metric,
                title=f"({'abcd'[2 * row_index + col]}) {metric}, {arch.upper()}",
            )
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tune_baseline(args: argparse.Namespace) -> int:
    """Grid search of the linear gains at N = 10 (Section V-B): minimise E_ts + E_ss among the
    gains that keep the gaps within limits and abs(u) <= 30 kN (the paper's input bound)."""
    grid_kp = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
    grid_kv = (2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
    for arch in ("pf", "bd"):
        cases = [
            (
                args.config,
                "linear",
                arch,
                10,
                args.rate,
                args.duration,
                args.t_s,
                args.seed,
                (kp, kv),
            )
            for kp in grid_kp
            for kv in grid_kv
        ]
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            rows = list(pool.map(run_case, cases))
        ok = [r for r in rows if r["gaps_within_limits"] and r["max_abs_u"] <= 30e3] or rows
        best = min(ok, key=lambda r: r["E_ts"] + r["E_ss"])
        print(
            f"{arch.upper()}: best kp={best['kp']:g}, kv={best['kv']:g} "
            f"(E_ts={best['E_ts']:.4g}, E_ss={best['E_ss']:.4g}); "
            f"{len(ok)}/{len(rows)} grid points kept the gaps within limits and |u| <= 30 kN"
        )
    return 0
