"""Tune the baselines of ``ppc compare`` for the Section V-A plant at 100 Hz, |u| <= 30 kN.

A small grid per law over its own gains (ACC: headway h, lambda; PATH CACC: C1, xi, omega_n;
Ploeg: h, kp, kd; linear PF/BD: kp, kv; each grid reaches gains where saturation or sampling
starts to cost), each point run as ``ppc compare`` runs it
(:func:`ppc_embedded.sim.compare.run_case` on :func:`ppc_embedded.sim.runner.run_many`): 120 s,
t_s = 10 s, N = 10 and 25, seeds 1-3, the same 15 % feedback-linearisation model error (mass
and drag) and the same V2V channel. Today's defaults (``--baseline-gains plexe``: Plexe's gains, the
1 kHz linear gains) are scored beside the grid, and a few points one step beyond the grid's
edge (``BEYOND``) where a first run's winner sat on it.

Objective, in this order:
1. on every run: no collision (every gap > Delta_col), abs(u) at the limit on at most 1 % of
   the ticks (mean over followers; a law chattering at the actuator limit is not a usable
   tuning), and for the constant-spacing laws (CACC, linear) every gap < Delta_con (the
   time-headway laws ACC and Ploeg exceed it by design: Delta_i + h v_i is 4 + 0.5 x 25 =
   16.5 m at 25 m/s for h = 0.5 s);
2. the smallest worst steady spacing error: max over runs and followers of ||e_i||_inf after t_s,
   e_i against the law's own spacing policy (the quantity a PPC funnel bounds);
3. ties: the smaller mean E_ss (eq. metric2) at N = 25.

    python benchmarks/tune_baselines.py [--laws acc cacc ...] [--jobs 2] [--write FILE]

``--write`` stores the winners as a gain set (``ppc compare --baseline-gains FILE``).
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

from ppc_embedded import load_config
from ppc_embedded.sim.baseline import PLEXE_GAINS, parse_gain_set
from ppc_embedded.sim.compare import Case, run_case
from ppc_embedded.sim.runner import run_many, values_or_raise

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = str(ROOT / "config" / "paper_pf_100hz.yaml")
GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "acc": {"headway": (0.3, 0.8, 1.2), "lam": (1.0, 4.0, 16.0, 64.0, 256.0)},
    "cacc": {"c1": (0.25, 0.75), "xi": (1.0, 2.0), "omega_n": (4.0, 8.0, 16.0, 32.0)},
    "ploeg": {"headway": (0.3, 0.5, 0.7), "kp": (4.0, 16.0, 64.0, 256.0), "kd": (0.7, 2.8, 11.2)},
    "linear-pf": {"kp": (64.0, 128.0, 256.0, 512.0), "kv": (32.0, 64.0, 128.0)},
    "linear-bd": {"kp": (64.0, 128.0, 256.0, 512.0), "kv": (32.0, 64.0, 128.0)},
}
# One step beyond the grid's edge where a first run's winner sat (2026-12-16): does more help?
BEYOND: dict[str, tuple[dict[str, float], ...]] = {
    "cacc": ({"c1": 0.75, "xi": 2.0, "omega_n": 48.0}, {"c1": 0.9, "xi": 2.0, "omega_n": 32.0}),
    "ploeg": (
        {"headway": 0.3, "kp": 1024.0, "kd": 11.2},
        {"headway": 0.3, "kp": 256.0, "kd": 45.0},
    ),
    "linear-pf": ({"kp": 1024.0, "kv": 128.0}, {"kp": 512.0, "kv": 192.0}),
    "linear-bd": ({"kp": 1024.0, "kv": 32.0}, {"kp": 512.0, "kv": 16.0}),
}
HEADWAY_LAWS = ("acc", "ploeg")
MAX_SATURATED = 0.01  # share of ticks at the input limit


def grid(law: str) -> list[dict[str, float]]:
    """Today's defaults (``plexe``) first, then every point of the law's grid and beyond it."""
    keys = GRIDS[law]
    points = [dict(zip(keys, values, strict=True)) for values in itertools.product(*keys.values())]
    points += BEYOND.get(law, ())
    return [PLEXE_GAINS[law], *(p for p in points if p != PLEXE_GAINS[law])]


def case(law: str, gains: dict[str, float], n: int, seed: int, args) -> Case:
    method, _, architecture = law.partition("-")
    return Case(
        SCENARIO,
        method,
        architecture or "pf",
        n,
        args.rate,
        args.duration,
        args.t_s,
        seed,
        u_max=args.u_max,
        model_error=args.model_error,
        law_gains=tuple(gains.items()),
    )


def score(law: str, rows: list[dict], connectivity_gap: float) -> dict:
    """The objective's terms over the runs of one grid point."""
    collisions = sum(r["collision"] for r in rows)
    too_far = 0 if law in HEADWAY_LAWS else sum(r["max_gap"] >= connectivity_gap for r in rows)
    chattering = sum(r["saturated_fraction"] > MAX_SATURATED for r in rows)
    big = [r for r in rows if r["N"] == max(r["N"] for r in rows)]
    return {
        "bad": collisions + too_far + chattering,
        "collisions": collisions,
        "worst_error": max(r["max_steady_error"] for r in rows),
        "e_ss_small": float(np.mean([r["E_ss"] for r in rows if r["N"] == rows[0]["N"]])),
        "e_ss_big": float(np.mean([r["E_ss"] for r in big])),
        "amplification": max(r["amplification_inf"] for r in rows),
        "peak_u": max(r["max_abs_u"] for r in rows),
        "saturated": max(r["saturated_fraction"] for r in rows),
        "min_gap": min(r["min_gap"] for r in rows),
        "max_gap": max(r["max_gap"] for r in rows),
    }


def tune(law: str, args, connectivity_gap: float) -> dict[str, float]:
    points = grid(law)
    runs = [(n, seed) for n in args.vehicles for seed in args.seeds]
    cases = [case(law, gains, n, seed, args) for gains in points for n, seed in runs]
    results = run_many(run_case, cases, workers=args.jobs, progress=False)
    rows = values_or_raise(results, lambda index: f"case {cases[index]}")
    scores = [
        score(law, rows[i * len(runs) : (i + 1) * len(runs)], connectivity_gap)
        for i in range(len(points))
    ]
    ranked = sorted(
        range(len(points)),
        key=lambda i: (scores[i]["bad"] > 0, scores[i]["worst_error"], scores[i]["e_ss_big"]),
    )
    small, big = args.vehicles[0], args.vehicles[-1]
    print(
        f"\n{law}: {len(points)} gain sets x {len(runs)} runs (N = {args.vehicles}, seeds "
        f"{args.seeds}); 'bad' = runs with a collision, u at the limit on > 1 % of ticks"
        + ("" if law in HEADWAY_LAWS else " or a gap >= Delta_con")
    )
    print(
        f"{'gains':36s} {'bad':>3s} {'worst|e|':>9s} {f'E_ss N={small}':>10s} "
        f"{f'E_ss N={big}':>10s} {'amp':>6s} {'peak|u|':>8s} {'sat':>6s} {'min gap':>8s} "
        f"{'max gap':>8s}"
    )
    for i in ranked:
        s = scores[i]
        text = " ".join(f"{k}={v:g}" for k, v in points[i].items())
        mark = " <- plexe set (today's default)" if i == 0 else ""
        mark = " <- WINNER" + mark if i == ranked[0] else mark
        print(
            f"{text:36s} {s['bad']:3d} {s['worst_error']:9.3g} {s['e_ss_small']:10.4g} "
            f"{s['e_ss_big']:10.4g} {s['amplification']:6.3g} {s['peak_u'] / 1e3:7.3g}k "
            f"{s['saturated']:6.2g} {s['min_gap']:8.3g} {s['max_gap']:8.3g}{mark}",
            flush=True,
        )
    if scores[ranked[0]]["bad"]:
        print(f"{law}: no gain set passed every run (see 'bad')")
    return points[ranked[0]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laws", nargs="+", choices=list(GRIDS), default=list(GRIDS))
    parser.add_argument("--vehicles", type=int, nargs="+", default=[10, 25])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--u-max", type=float, default=30000.0)
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--t-s", type=float, default=10.0)
    parser.add_argument("--model-error", type=float, default=0.15)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--write", type=Path, help="store the winners as a gain set (YAML)")
    args = parser.parse_args()
    args.vehicles.sort()
    started = time.perf_counter()
    connectivity_gap = load_config(SCENARIO).connectivity_gap
    winners = {law: tune(law, args, connectivity_gap) for law in args.laws}
    parse_gain_set(winners, "winners")  # the same validation as --baseline-gains FILE
    print(f"\n{time.perf_counter() - started:.0f} s wall; winners:")
    lines = [
        f"{law}: {{{', '.join(f'{k}: {v:g}' for k, v in g.items())}}}" for law, g in winners.items()
    ]
    print("\n".join(lines))
    if args.write:
        header = (
            f"# Written by `python benchmarks/tune_baselines.py --write {args.write}` "
            f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}): rate {args.rate:g} Hz, "
            f"|u| <= {args.u_max:g} N, model error {100 * args.model_error:g} %, N = "
            f"{args.vehicles}, seeds {args.seeds}, T = {args.duration:g} s.\n"
        )
        args.write.write_text(header + "\n".join(lines) + "\n", encoding="utf-8")
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
