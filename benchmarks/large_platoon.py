"""config/large_pf_100hz.yaml over seeds and platoon sizes, and under V2V delay, loss and outage.

Per N (over the seeds): funnels held on every seed, the worst funnel margin, peak |u|, the
string amplification max_i ||e_i||_inf / ||e_1||_inf (t >= t_s, worst seed), the worst steady
gap error max_i ||e_i||_inf (t >= t_s) and its ratio to the smallest N's, mean E_ss (eq. metric2).
Then, at the largest N: V2V with delay/loss/relay hops, V2V lost at 30 s, lost at 30 s and
restored at 60 s (for these the nominal funnel is left on purpose while degraded, so the
verdict is the gap band: no collision, no gap above Delta_con).

    python benchmarks/large_platoon.py [--config config/large_pf_relay_100hz.yaml]
                                       [--seeds 1-10] [--vehicles 10 25 50 100 150]
                                       [--rho-inf 0.05 --kp 0.0125 --ki 0]  (default: the config's)

E_ss also for the V2V cases (eq. metric2 over the whole run, degraded spells included).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ppc_embedded import load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.v2v import V2VSpec

CONFIG = Path(__file__).resolve().parents[1] / "config" / "large_pf_100hz.yaml"
T_S = 10.0
CASES = {
    "delay 100 ms, loss 20 %, hop 10 ms": V2VSpec(delay=0.1, loss=0.2, hop_delay=0.01),
    "lost at 30 s": V2VSpec(lost_after=30.0),
    "lost at 30 s, back at 60 s": V2VSpec(lost_after=30.0, restored_at=60.0),
}


def seeds(text: str) -> list[int]:
    low, _, high = text.partition("-")
    return list(range(int(low), int(high or low) + 1))


def run(config, seed: int, v2v: V2VSpec | None = None) -> dict:
    config = config.replace("simulation", seed=seed)
    result = simulate(config, backend="batch", v2v=v2v, t_s=T_S, record_hz=config.rate_hz)
    m = result.metrics
    late = result.t >= T_S
    peak = np.abs(result.e_p[late]).max(axis=0)
    return {
        "held": bool(m.funnel_held.all()),
        "margin": float(m.position_margin.min()),
        "peak_u": float(m.max_abs_output.max()),
        "amplification": float(peak.max() / peak[0]),
        "amplification_l2": float(m.amplification_l2),
        "worst_error": float(peak.max()),
        "e_ss": float(m.e_ss),
        "min_gap": float(m.min_gap.min()),
        "max_gap": float(m.max_gap.max()),
        "v2v_lost_ticks": int(((result.flags & 512) != 0).sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=CONFIG, help="default: %(default)s")
    parser.add_argument("--seeds", type=seeds, default=seeds("1-10"), help="e.g. 1-10")
    parser.add_argument("--vehicles", type=int, nargs="+", default=[10, 25, 50, 100, 150])
    parser.add_argument("--rho-inf", type=float, help="funnel.rho_inf instead of the config's")
    parser.add_argument("--kp", type=float, help="gains.kp instead of the config's")
    parser.add_argument("--ki", type=float, help="gains.ki instead of the config's")
    args = parser.parse_args()
    base = load_config(args.config)
    if args.rho_inf is not None:
        base = base.replace("funnel", rho_inf=args.rho_inf)
    if args.kp is not None:
        base = base.replace("gains", kp=args.kp)
    if args.ki is not None:
        base = base.replace("gains", ki=args.ki)
    print(f"rho_inf {base.funnels[0].rho_inf:g} m, kp {base.kp[0]:g}, ki {base.ki:g}")
    print(
        f"{args.config.name}: {base.rate_hz:g} Hz, |u| <= {base.output_limit:g} N, "
        f"seeds {args.seeds}"
    )
    print(
        f"{'N':>4} {'held':>6} {'margin':>7} {'peak|u| N':>10} {'amplif.':>8} "
        f"{'amp<=1':>6} {'L2 amp':>6} {'worst |e| m':>11} {'vs N0':>6} {'E_ss':>9} "
        f"{'gaps m':>13} {'s/run':>6}"
    )
    reference = None
    for n in args.vehicles:
        config = base.replace(vehicles=n)
        start = time.perf_counter()
        runs = [run(config, seed) for seed in args.seeds]
        seconds = (time.perf_counter() - start) / len(runs)
        worst = max(r["worst_error"] for r in runs)
        reference = reference or worst
        held = sum(r["held"] for r in runs)
        print(
            f"{n:4d} {held:3d}/{len(runs):<2d} {min(r['margin'] for r in runs):7.3f} "
            f"{max(r['peak_u'] for r in runs):10.0f} "
            f"{max(r['amplification'] for r in runs):8.3f} "
            f"{sum(r['amplification'] <= 1.0 for r in runs):3d}/{len(runs):<2d} "
            f"{max(r['amplification_l2'] for r in runs):6.3f} {worst:11.4f} "
            f"{worst / reference:6.3f} {np.mean([r['e_ss'] for r in runs]):9.2f} "
            f"{min(r['min_gap'] for r in runs):6.3f}-{max(r['max_gap'] for r in runs):6.3f} "
            f"{seconds:6.2f}"
        )
    n = args.vehicles[-1]
    config = base.replace(vehicles=n)
    limits = f"(Delta_col, Delta_con) = ({config.collision_gap:g}, {config.connectivity_gap:g}) m"
    print(f"\nV2V cases at N = {n}; gap band {limits}")
    for name, v2v in CASES.items():
        runs = [run(config, seed, v2v) for seed in args.seeds]
        low = min(r["min_gap"] for r in runs)
        high = max(r["max_gap"] for r in runs)
        inside = low > config.collision_gap and high < config.connectivity_gap
        held = sum(r["held"] for r in runs)
        print(
            f"  {name:36s} nominal funnels held {held}/{len(runs)}, "
            f"margin {min(r['margin'] for r in runs):8.3f}, "
            f"peak |u| {max(r['peak_u'] for r in runs):6.0f} N, "
            f"E_ss {np.mean([r['e_ss'] for r in runs]):.3g}, gaps {low:.3f}-{high:.3f} m "
            f"({'inside the band' if inside else 'OUTSIDE the band'})"
        )


if __name__ == "__main__":
    main()
