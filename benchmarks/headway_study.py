"""Constant time-headway spacing inside the PPC funnels (``platoon.headway``): does it make
PPC-PF string stable at 100 Hz under |u| <= 30 kN without V2V, and the V2V-lost fallback safe?

Designs (Section V-A plant: leader 0 -> 25 m/s, masses 500-1500 kg, disturbances; batch
simulator, 100 Hz, 120 s, t_s = 10 s):

* ``a``: radar only (gap + own speed), no ``cooperative:`` section: config/paper_pf_100hz.yaml's
  velocity stage with ``headway`` h (d_0 = 4 m, the band's centre, so ``m_lower = m_upper =
  3.8 m - h max_speed``, see docs/headway.md) and kp set for a linear position gain ``K_p``
  (1/s) at the funnel floor: ``K_p = 4 kp / rho_inf^2`` for a centred funnel;
* ``d``: design a with a first-order actuator lag (``simulation.vehicle.actuator_lag``) and, for
  larger h, a wider ``connectivity_gap``;
* ``b``: config/large_pf_100hz.yaml (leader speed + acceleration over V2V) with headway h;
* ``c``: design b with V2V lost at 30 s (fallback ``hold``, or ``range_rate``).

The gains of the shipped files are pinned below (the study must not move when they are
re-tuned). Per row, over the seeds: runs with every funnel held, runs with a collision
(min gap <= Delta_col), the gap range against (Delta_col, Delta_con), the string amplification
``max_i ||e_i||_inf / ||e_1||_inf`` (errors against the row's own spacing policy d_0 + h v_i,
t >= t_s, worst seed), the peak |u|, the worst steady error ``max_i ||e_i||_inf``.

    python benchmarks/headway_study.py [--seeds 1-3] [--vehicles 10 25 50 150] [--rows a1 a2 ..]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

from ppc_embedded import ConfigError, load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.v2v import V2VSpec

CONFIG = Path(__file__).resolve().parents[1] / "config"
T_S = 10.0
TOP_SPEED = 30.0  # guards.max_speed [m/s]: the headway's bounds hold up to it (leader: 25 m/s)
# the shipped files' values when the study ran, pinned (large_pf_100hz.yaml later moved to
# rho_inf 0.1, kp 0.025)
PAPER_PF_100HZ = {"funnel": {"rho_inf": 0.84922148701323}, "gains": {"kv": 52648.93405349007}}
LARGE_PF_100HZ = {"funnel": {"rho_inf": 0.05}, "gains": {"kp": 0.0125, "kv": 250000.0}}


@dataclass(frozen=True)
class Row:
    design: str
    headway: float
    note: str
    base: str  # config file
    sections: dict = field(default_factory=dict)  # section -> values replaced in the base
    position_gain: float | None = None  # K_p [1/s] at the floor (design a: sets kp and d_0)
    v2v: V2VSpec | None = None


def radar(
    headway: float,
    position_gain: float,
    rho_inf: float,
    kv_scale: float = 1.0,
    lag: float = 0.0,
    connectivity: float | None = None,
) -> Row:
    kv = PAPER_PF_100HZ["gains"]["kv"] * kv_scale
    note = f"K_p {position_gain:g}/s, rho_inf {rho_inf:g} m"
    sections: dict = {"funnel": {"rho_inf": rho_inf}, "gains": {"kv": kv}}
    if kv_scale != 1.0:
        note += f", kv x {kv_scale:g}"
    if connectivity is not None:
        sections = {"platoon": {"connectivity_gap": connectivity}, **sections}
        note += f", Delta_con {connectivity:g} m"
    if lag:
        sections["vehicle"] = {"actuator_lag": lag}
        note += f", actuator lag {lag:g} s"
    return Row("d" if lag else "a", headway, note, "paper_pf_100hz.yaml", sections, position_gain)


def cooperative(headway: float, note: str, v2v=None, **cooperative_values) -> Row:
    sections = {key: dict(value) for key, value in LARGE_PF_100HZ.items()}
    if cooperative_values:
        sections["cooperative"] = cooperative_values
    return Row("c" if v2v else "b", headway, note, "large_pf_100hz.yaml", sections, None, v2v)


LOST = V2VSpec(lost_after=30.0)
ROWS = {
    "a0": Row("a", 0.0, "paper_pf_100hz.yaml as shipped", "paper_pf_100hz.yaml"),
    "a1": radar(0.01, 40.2, 0.849),
    "a2": radar(0.02, 40.2, 0.849),
    "a3": radar(0.03, 40.2, 0.849),
    "a4": radar(0.05, 40.2, 0.849),
    "a5": radar(0.1, 40.2, 0.849),
    "a6": radar(0.1, 25.0, 1.2),
    "a7": radar(0.03, 60.0, 0.6),
    "a8": radar(0.03, 80.0, 0.45),
    "a9": radar(0.02, 100.0, 0.35),
    "a10": radar(0.04, 60.0, 0.6),
    "a11": radar(0.05, 60.0, 0.6),
    "a12": radar(0.04, 80.0, 0.45),
    "a13": radar(0.035, 80.0, 0.45),
    "a14": radar(0.027, 150.0, 0.2),
    "a15": radar(0.03, 150.0, 0.2),
    "a16": radar(0.04, 60.0, 0.6, 0.7),
    "a17": radar(0.05, 60.0, 0.6, 0.6),
    "a18": radar(0.04, 80.0, 0.45, 0.6),
    "a19": radar(0.1, 25.0, 1.2, 0.5),
    "a20": radar(0.03, 150.0, 0.2, 0.7),
    "a21": radar(0.04, 40.2, 0.849),
    "a22": radar(0.03, 50.0, 0.76),
    "d0": radar(0.03, 40.2, 0.849, lag=0.1),
    "d1": radar(0.2, 15.0, 2.0, lag=0.1, connectivity=18.0),
    "d2": radar(1.0, 3.0, 10.0, 0.1, lag=0.1, connectivity=85.0),
    "b0": cooperative(0.0, "large_pf_100hz.yaml (rho_inf 0.05, kp 0.0125)"),
    "b1": cooperative(0.02, "same gains"),
    "b2": cooperative(0.05, "same gains"),
    "c0": cooperative(0.0, "lost at 30 s, fallback hold", LOST),
    "c1": cooperative(0.03, "lost at 30 s, fallback hold", LOST),
    "c2": cooperative(0.1, "lost at 30 s, fallback hold", LOST),
    "c3": cooperative(0.0, "lost at 30 s, fallback range_rate", LOST, fallback="range_rate"),
    "c4": cooperative(0.1, "lost at 30 s, fallback range_rate", LOST, fallback="range_rate"),
}


def configure(row: Row, vehicles: int, seed: int):
    """The row's config: its base file, the pinned sections, the headway and d_0."""
    config = load_config(CONFIG / row.base)
    for section, values in row.sections.items():
        if section == "vehicle":  # merged into simulation.vehicle
            vehicle = {**config.raw["simulation"]["vehicle"], **values}
            config = config.replace("simulation", vehicle=vehicle)
        else:
            config = config.replace(section, **values)
    platoon = {"vehicles": vehicles}
    initial_gap = config.funnel(1).desired_gap
    if row.position_gain is not None:
        # d_0 centred: m_lower = d_0 - h v_top - Delta_col = Delta_con - d_0 - h v_top = m_upper
        initial_gap = (config.collision_gap + config.connectivity_gap) / 2.0
        rho_inf = config.funnel(1).rho_inf
        platoon["desired_gap"] = initial_gap
        config = config.replace("gains", kp=row.position_gain * rho_inf**2 / 4.0)
    config = config.replace("guards", max_speed=TOP_SPEED)
    config = config.replace("platoon", headway=row.headway, **platoon)
    return config.replace(
        "simulation", seed=seed, initial={"gaps": initial_gap, "speeds": 0.0}, duration=120.0
    )


def run(row: Row, vehicles: int, seed: int) -> dict:
    config = configure(row, vehicles, seed)
    m = simulate(config, backend="batch", t_s=T_S, v2v=row.v2v, record_hz=10.0).metrics
    return {
        "held": bool(m.funnel_held.all()),
        "collision": bool((m.min_gap <= config.collision_gap).any()),
        "min_gap": float(m.min_gap.min()),
        "max_gap": float(m.max_gap.max()),
        "amplification": float(m.amplification_inf),
        "peak_u": float(m.max_abs_output.max()),
        "worst_error": float(m.peak_error.max()),
        "d0": config.funnel(1).desired_gap,
        "kp": config.kp[0],
    }


def seeds(text: str) -> list[int]:
    low, _, high = text.partition("-")
    return list(range(int(low), int(high or low) + 1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=seeds, default=seeds("1-3"), help="e.g. 1-10")
    parser.add_argument("--vehicles", type=int, nargs="+", default=[10, 25, 50, 150])
    parser.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    args = parser.parse_args()
    print(
        f"100 Hz, |u| <= 30 kN, 120 s, seeds {args.seeds[0]}-{args.seeds[-1]}, "
        f"guards.max_speed {TOP_SPEED:g} m/s, band (0.2, 7.8) m"
    )
    print(
        f"{'row':4} {'h s':>5} {'d0 m':>5} {'kp':>8} {'N':>4} {'held':>5} {'coll':>5} "
        f"{'gaps m':>15} {'amplif':>8} {'peak|u|':>8} {'worst|e|':>9} {'s/run':>6}  design"
    )
    for name in args.rows:
        row = ROWS[name]
        for n in args.vehicles:
            start = time.perf_counter()
            try:
                runs = [run(row, n, seed) for seed in args.seeds]
            except ConfigError as exc:  # the band leaves no room for this h and rho_inf
                print(f"{name:4} {row.headway:5.2f} infeasible: {str(exc).split(': ', 1)[1]}")
                break
            seconds = (time.perf_counter() - start) / len(runs)
            k = len(runs)
            print(
                f"{name:4} {row.headway:5.2f} {runs[0]['d0']:5.2f} {runs[0]['kp']:8.4g} {n:4d} "
                f"{sum(r['held'] for r in runs):2d}/{k:<2d} {sum(r['collision'] for r in runs):2d}"
                f"/{k:<2d} {min(r['min_gap'] for r in runs):7.2f}-"
                f"{max(r['max_gap'] for r in runs):7.2f} "
                f"{max(r['amplification'] for r in runs):8.3f} "
                f"{max(r['peak_u'] for r in runs):8.0f} "
                f"{max(r['worst_error'] for r in runs):9.3f} {seconds:6.1f}  "
                f"{row.design}: {row.note}",
                flush=True,
            )


if __name__ == "__main__":
    main()
