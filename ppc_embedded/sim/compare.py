"""``ppc compare``: PPC against baseline laws on the same plant and draws, against N.

Rows: PPC-PF/BD with the comparative-study settings of the paper's Section V-B (the Section V-A
gains, ``rho_inf = 0.5 sigma_min(S) / sqrt(N)``, convergence ``exp(-2 t)`` for rho_p and rho_v),
PPC with given configs as they are (``--ppc CONFIG``, re-sized to N), the linear PF/BD laws
(gains tuned once at N = 10, ``--tune-baseline`` repeats that search) and the Plexe laws (ACC,
PATH CACC, Ploeg's CACC; :mod:`ppc_embedded.sim.baseline`), and any other
:class:`~ppc_embedded.sim.baseline.LongitudinalLaw` named ``MODULE:CLASS`` in ``--methods`` (a
study's law, e.g. ``studies.sampled_funnel.law:SampledFunnel`` from a checkout; a law with a
``prescribed_funnel`` is judged by that funnel). ``--baseline-gains`` chooses the
baselines' gains: ``plexe`` (default: Plexe's defaults, the 1 kHz linear gains), ``tuned`` (tuned
for this plant at 100 Hz by ``benchmarks/tune_baselines.py``) or a YAML gain set. Everything
runs in the sampled-data mode at ``--rate`` on the same vehicles (seeded), in parallel over
the machine's cores.

Per row: E_ts and E_ss (eqs. metric, metric2), the string amplification (``sim.metrics``), peak
abs(u), min/max gap, collision (a gap <= Delta_col). Errors are measured against each law's own
spacing policy (``Delta_i + h v_i`` for the time-headway laws ACC and Ploeg).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib
import itertools
import math
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ppc_embedded.config import ConfigError, PlatoonConfig, load_config
from ppc_embedded.sim.baseline import (
    GAIN_SETS,
    LAWS,
    PLEXE_GAINS,
    LinearBaseline,
    LongitudinalLaw,
    gain_set,
)
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.leaders import PROFILES as ROAD_PROFILES
from ppc_embedded.sim.metrics import Tracker
from ppc_embedded.sim.v2v import KEYS as V2V_KEYS
from ppc_embedded.sim.v2v import add_v2v_arguments, v2v_from_args, v2v_spec

__all__ = [
    "Case",
    "add_arguments",
    "comparison_config",
    "law_class",
    "run",
    "run_case",
    "sigma_min_s",
]

DEFAULT_N = (10, 25, 50, 100, 150)
PAPER_GAINS = {"pf": (0.1, 100.0), "bd": (10.0, 1000.0)}  # Section V-A
METHODS = ("ppc", "linear", *LAWS)


class Case(NamedTuple):
    """One run of the comparison (a tuple, so that it pickles for any pool)."""

    source: str  # the scenario's config (vehicles, leader, plant)
    method: str  # ppc | linear | acc | cacc | ploeg | MODULE:CLASS | ppc:CONFIG (as it is)
    architecture: str
    n: int
    rate: float
    duration: float
    t_s: float
    seed: int
    gains: tuple[float, float] | None = None  # linear / ppc (kp, kv) override
    u_max: float | None = None  # limits.output override [N]
    v2v_delay: float | None = None  # s (at least one tick); None: the config's simulation.v2v
    model_error: float = 0.15  # the baselines' feedback-linearisation model error
    law_gains: tuple[tuple[str, float], ...] = ()  # a baseline's gains (keyword, value); () Plexe's
    v2v: tuple[tuple[str, float | None], ...] = ()  # simulation.v2v keys set for every law
    leader: str | None = None  # simulation.leader.profile for every law; None: the config's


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
    parser.add_argument(
        "--leader",
        choices=("paper", *ROAD_PROFILES),
        help="the leader profile of every run, with its defaults (sim.leaders; default: the "
        "config's simulation.leader)",
    )
    parser.add_argument("--u-max", type=float, help="input bound abs(u) <= U for every law [N]")
    parser.add_argument(
        "--methods",
        nargs="+",
        type=_method,
        default=list(METHODS),
        help=f"laws to compare: {', '.join(METHODS)} (default: all) or MODULE:CLASS, a "
        "LongitudinalLaw importable here (a study's law)",
    )
    parser.add_argument(
        "--ppc",
        nargs="+",
        default=[],
        metavar="CONFIG",
        help="PPC configs compared as they are (gains, funnels), re-sized to each N",
    )
    add_v2v_arguments(
        parser.add_argument_group(
            "V2V channel of CACC, Ploeg and the cooperative PPC configs (on top of each "
            "config's simulation.v2v; sim.v2v)"
        )
    )
    parser.add_argument(
        "--model-error",
        type=float,
        default=0.15,
        help="relative error of the baselines' mass and drag model (feedback linearisation)",
    )
    parser.add_argument(
        "--baseline-gains",
        default="plexe",
        metavar="|".join(GAIN_SETS) + "|FILE",
        help="gains of the baselines: Plexe's defaults (and the 1 kHz linear gains), the gains "
        "tuned for the Section V-A plant at 100 Hz, or a YAML file {law: {gain: value}} "
        "(laws acc, cacc, ploeg, linear-pf, linear-bd; default: plexe)",
    )
    parser.add_argument(
        "--jobs", type=int, default=os.cpu_count() or 1, help="Dask workers on this machine"
    )
    parser.add_argument(
        "--scheduler", help="run the cases on this Dask scheduler (tcp://HOST:PORT)"
    )
    parser.add_argument("--out", type=Path, default=Path("out/compare"))
    parser.add_argument(
        "--tune-baseline",
        action="store_true",
        help="grid-search the linear gains at N = 10 and print them",
    )


def law_class(method: str) -> type[LongitudinalLaw] | None:
    """The baseline law of ``method``: a built-in (:data:`~ppc_embedded.sim.baseline.LAWS`), or
    ``MODULE:CLASS`` imported with the working directory on ``sys.path`` (as uvicorn's
    ``--app-dir .``: a checkout's ``studies`` from the ``ppc`` command); None for ``ppc``,
    ``linear`` and ``ppc:CONFIG``."""
    if method in LAWS:
        return LAWS[method]
    module_name, colon, class_name = method.partition(":")
    if not colon or module_name == "ppc":
        return None
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        law = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(
            f"{method}: cannot import {class_name} from {module_name}: {exc}"
        ) from None
    if not (isinstance(law, type) and issubclass(law, LongitudinalLaw) and law.name):
        raise ConfigError(f"{method}: not a LongitudinalLaw with a name")
    return law


def _method(text: str) -> str:
    """``--methods`` entries: a built-in name or an importable ``MODULE:CLASS``."""
    if text in METHODS:
        return text
    try:
        if law_class(text) is not None:
            return text
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    raise argparse.ArgumentTypeError(f"{text!r}: not one of {', '.join(METHODS)} nor MODULE:CLASS")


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


def case_config(case: Case) -> PlatoonConfig:
    """The config of one case: the comparison settings, or a given PPC config re-sized to N in
    the scenario's world (its ``simulation`` section, seed and duration)."""
    base = load_config(case.source)
    scenario = comparison_config(
        base, case.n, case.architecture, case.rate, case.duration, case.seed
    )
    if case.method.startswith("ppc:"):
        given = load_config(case.method[4:]).replace(vehicles=case.n, rate_hz=case.rate)
        world = {**dict(base.raw.get("simulation") or {}), "duration": case.duration}
        scenario = given.replace("simulation", **{**world, "seed": case.seed, "initial": {}})
    if case.u_max is not None:
        scenario = scenario.replace("limits", output=case.u_max)
    if case.leader is not None:
        scenario = scenario.replace("simulation", leader={"profile": case.leader})
    if case.v2v:  # the same channel for every law: PPC's engine and the baselines' inbox
        given = dict((scenario.raw.get("simulation") or {}).get("v2v") or {})
        scenario = scenario.replace("simulation", v2v={**given, **dict(case.v2v)})
    return scenario


def run_case(case: tuple) -> dict:
    """One (method, architecture, N) run; module-level so that it pickles for the pool."""
    case = Case(*case)
    config = case_config(case)
    method = case.method
    law = law_class(method)
    factory = None
    kp, kv = config.kp[0], config.kv[0]
    if case.gains is not None and not method.startswith("ppc:"):
        kp, kv = case.gains
        if method == "ppc":
            config = config.replace("gains", kp=kp, kv=kv)
    law_gains = dict(case.law_gains)
    if not law_gains and method == "linear":
        law_gains = PLEXE_GAINS[_row_name(method, case.architecture)]
    elif not law_gains and law is not None:
        law_gains = dict(law.default_gains)
    if method == "linear":
        kp, kv = case.gains or (law_gains["kp"], law_gains["kv"])

        def factory(cfg, plant):
            return LinearBaseline(cfg, plant, kp, kv, seed=case.seed, model_error=case.model_error)

    elif law is not None:
        kp = kv = math.nan

        def factory(cfg, plant):
            return law(
                cfg,
                plant,
                **law_gains,
                seed=case.seed,
                v2v_delay=case.v2v_delay,
                model_error=case.model_error,
            )

    started = time.perf_counter()
    laws: list = []
    if factory is not None:
        law_factory = factory

        def factory(cfg, plant):
            laws.append(law_factory(cfg, plant))
            return laws[0]

    funnel = None if law is None else law.prescribed_funnel(law_gains)
    if funnel is not None:  # judged by the funnel it promises
        config = config.replace("funnel", **funnel)
    # a time-headway law's errors are measured against its own policy: every tick recorded
    record_hz = config.rate_hz if law is not None and law.headway else 10.0
    v2v = None  # the same V2V delay for PPC's cooperative configs as for CACC and Ploeg
    if case.v2v_delay is not None and factory is None:
        v2v = dataclasses.replace(v2v_spec(config), delay=case.v2v_delay)
    result = simulate(config, t_s=case.t_s, controllers=factory, record_hz=record_hz, v2v=v2v)
    m = result.metrics
    if laws and laws[0].headway:
        m = _metrics_with_headway(result, laws[0].headway, case.t_s)
    return {
        "method": method,
        "law": law.name if law is not None else method,
        "v2v": dataclasses.replace(
            v2v_spec(config), **({} if case.v2v_delay is None else {"delay": case.v2v_delay})
        ).summary,
        "architecture": case.architecture if law is None else "pf",
        "judged_by_funnel": law is None or funnel is not None,
        "N": case.n,
        "E_ts": m.e_ts,
        "E_ss": m.e_ss,
        "amplification_inf": m.amplification_inf,
        "amplification_l2": m.amplification_l2,
        "string_stable": m.string_stable,
        "funnels_held": bool(m.funnel_held.all()),
        "collision": bool(m.min_gap.min() <= config.collision_gap),
        "gaps_within_limits": bool(
            m.min_gap.min() > config.collision_gap and m.max_gap.max() < config.connectivity_gap
        ),
        "min_gap": float(m.min_gap.min()),
        "max_gap": float(m.max_gap.max()),
        "max_abs_u": float(m.max_abs_output.max()),
        "saturated_fraction": float(m.saturated_fraction.mean()),
        "rho_inf": config.funnels[0].rho_inf,
        "kp": kp,
        "kv": kv,
        "gains": " ".join(f"{k}={v:g}" for k, v in law_gains.items()),  # "" for PPC
        "max_steady_error": float(m.peak_error.max()),
        "wall_s": time.perf_counter() - started,
    }


def _metrics_with_headway(result, headway: float, t_s: float):
    """The run's metrics with errors against ``Delta_i + headway v_i`` (every tick recorded)."""
    tracker = Tracker(result.config, t_s, result.spec.duration, headway=headway)
    dt = 1.0 / result.config.rate_hz
    tracker.update(result.t, dt, result.positions, result.speeds, result.outputs, result.flags)
    return tracker.metrics()


def _row_name(method: str, architecture: str) -> str:
    """The baseline's name in a gain set (``acc``, ``linear-pf``, ``sampled``, ...)."""
    if method == "linear":
        return f"linear-{architecture}"
    law = law_class(method)
    return law.name if law is not None else method


def cases_of(args: argparse.Namespace) -> list[Case]:
    """The runs of ``ppc compare``: each method on each architecture it has, for each N."""
    laws = {m: law_class(m) for m in args.methods}  # the Plexe-type laws are PF: no rear sensor
    methods = [(m, a) for m, law in laws.items() for a in (("pf",) if law else ("pf", "bd"))]
    methods += [(f"ppc:{path}", load_config(path).architecture) for path in args.ppc]
    common = (args.rate, args.duration, args.t_s, args.seed, None, args.u_max, args.v2v_delay)
    common += (args.model_error,)
    given = {k: getattr(args, f"v2v_{k}", None) for k in V2V_KEYS if k != "delay"}
    if any(v is not None for v in given.values()):  # validated once, here, like the YAML
        v2v_from_args(load_config(args.config), args)
    v2v = tuple(
        (k, None if (v == 0 and k in ("rate_hz", "burst", "range")) else v)
        for k, v in given.items()
        if v is not None
    )
    rows = {**PLEXE_GAINS, **{law.name: law.default_gains for law in laws.values() if law}}
    gains = gain_set(args.baseline_gains, rows)
    return [
        Case(
            args.config,
            method,
            arch,
            n,
            *common,
            tuple(gains.get(_row_name(method, arch), {}).items()),
            v2v,
            args.leader,
        )
        for (method, arch), n in itertools.product(methods, args.vehicles)
    ]


def run(args: argparse.Namespace) -> int:
    if args.tune_baseline:
        return tune_baseline(args)
    started = time.perf_counter()
    rows = _run_all(cases_of(args), args.jobs, args.scheduler)
    args.out.mkdir(parents=True, exist_ok=True)
    _write_csv(rows, args.out / "compare.csv")
    print(format_table(rows, args))
    plot(rows, args.out / "compare.png")
    print(f"wrote {args.out / 'compare.csv'}, {args.out / 'compare.png'}")
    print(f"{len(rows)} runs in {time.perf_counter() - started:.0f} s wall")
    return 0


def _run_all(cases: list[tuple], jobs: int, scheduler: str | None = None) -> list[dict]:
    """Every case on Dask (:func:`ppc_embedded.sim.runner.run_many`), a line per finished run."""
    from ppc_embedded.sim.runner import run_many, values_or_raise

    def show(result) -> None:
        if not result.ok:
            print(f"  case {cases[result.index]}: FAILED {result.error}", flush=True)
            return
        row = result.value
        print(
            f"  {_label(row):22s} N={row['N']:<4d} "
            f"E_ts={row['E_ts']:.4g} E_ss={row['E_ss']:.4g} "
            f"{_verdict(row)} "
            f"({row['wall_s']:.0f} s)",
            flush=True,
        )

    results = run_many(
        run_case, cases, scheduler=scheduler, workers=jobs, progress=False, on_result=show
    )
    return values_or_raise(results, lambda index: f"case {cases[index]}")


def _label(row: dict) -> str:
    method = row["method"]
    if method.startswith("ppc:"):
        return f"ppc-{row['architecture']} {Path(method[4:]).stem}"
    return f"{row['law']}-{row['architecture']}"


def _verdict(row: dict) -> str:
    if row["collision"]:
        return "COLLISION"
    if row["judged_by_funnel"]:
        return "funnels held" if row["funnels_held"] else "funnel LOST"
    return "gaps within limits" if row["gaps_within_limits"] else "gap limits violated"


def format_table(rows: list[dict], args: argparse.Namespace) -> str:
    """One line per law and N, in the order the laws were given."""
    lines = [
        f"sampled at {args.rate:g} Hz, T = {args.duration:g} s, t_s = {args.t_s:g} s"
        + (f", abs(u) <= {args.u_max:g} N" if args.u_max is not None else "")
        + f", baselines' model error {100 * args.model_error:g}%"
        + f", baseline gains {args.baseline_gains}"
        + "; E_ts, E_ss: eqs. metric, metric2; amp: max_i ||e_i|| / ||e_1|| after t_s",
        "V2V: " + "; ".join(sorted({r["v2v"] for r in rows})),
        f"{'law':30s} {'N':>4s} {'E_ts':>9s} {'E_ss':>9s} {'amp_inf':>8s} {'amp_l2':>8s} "
        f"{'peak|u| kN':>10s} {'min gap':>8s} {'max gap':>8s}  verdict",
    ]
    for r in sorted(rows, key=lambda r: (_label(r), r["N"])):
        lines.append(
            f"{_label(r):30s} {r['N']:4d} {r['E_ts']:9.3g} {r['E_ss']:9.3g} "
            f"{r['amplification_inf']:8.3g} {r['amplification_l2']:8.3g} "
            f"{r['max_abs_u'] / 1e3:10.3g} {r['min_gap']:8.3g} {r['max_gap']:8.3g}  "
            f"{_verdict(r)}"
        )
    return "\n".join(lines)


def _write_csv(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def plot(rows: list[dict], path: Path) -> None:
    """E_ts, E_ss, string amplification and peak abs(u) against N, one line per law; red
    crosses mark runs with a collision or a lost PPC funnel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("E_ts", "E_ts", True),
        ("E_ss", "E_ss", True),
        ("amplification_inf", r"$\max_i \|e_i\|_\infty / \|e_1\|_\infty$", True),
        ("max_abs_u", "peak |u| [N]", False),
    )
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    labels = list(dict.fromkeys(_label(r) for r in rows))
    for ax, (key, name, log) in zip(axes.flat, panels, strict=True):
        for label in labels:
            data = sorted((r for r in rows if _label(r) == label), key=lambda r: r["N"])
            n = [r["N"] for r in data]
            ax.plot(n, [r[key] for r in data], "o-", ms=4, label=label)
            bad = [r for r in data if r["collision"] or not _held(r)]
            ax.plot([r["N"] for r in bad], [r[key] for r in bad], "rx", ms=9)
        if log:
            ax.set_yscale("log")
        ax.set(xlabel="N", ylabel=name, title=name)
        ax.grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _held(row: dict) -> bool:
    """PPC and laws with a prescribed funnel are held to it; the others only to gap limits."""
    return row["funnels_held"] if row["judged_by_funnel"] else True


def tune_baseline(args: argparse.Namespace) -> int:
    """Grid search of the linear gains at N = 10 (Section V-B): minimise E_ts + E_ss among the
    gains that keep the gaps within limits and abs(u) <= 30 kN (the paper's input bound)."""
    grid_kp = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
    grid_kv = (2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
    for arch in ("pf", "bd"):
        cases = [
            Case(
                args.config,
                "linear",
                arch,
                10,
                args.rate,
                args.duration,
                args.t_s,
                args.seed,
                (kp, kv),
                args.u_max,
            )
            for kp in grid_kp
            for kv in grid_kv
        ]
        rows = _run_all(cases, args.jobs, args.scheduler)
        ok = [r for r in rows if r["gaps_within_limits"] and r["max_abs_u"] <= 30e3] or rows
        best = min(ok, key=lambda r: r["E_ts"] + r["E_ss"])
        print(
            f"{arch.upper()}: best kp={best['kp']:g}, kv={best['kv']:g} "
            f"(E_ts={best['E_ts']:.4g}, E_ss={best['E_ss']:.4g}); "
            f"{len(ok)}/{len(rows)} grid points kept the gaps within limits and |u| <= 30 kN"
        )
    return 0
