"""``ppc check CONFIG``: can this config go on a vehicle at its tick rate?

Two pieces of evidence, and a verdict with its reasons:

1. **An estimate of the tick rate the loops need.** Each stage of the law is a first-order loop
   around its operating point: the position stage must produce the leader's top speed, less
   what the ``cooperative:`` speed feed-forward sends (:func:`carried_share`) (PF; under
   BD the first follower carries ``N`` times that, since ``v_d = kp S^T g`` means
   ``g = S^-T v / kp``), the velocity stage must produce the force for the top speed, the top
   acceleration and the largest disturbance of the heaviest vehicle (from the ``simulation``
   section's ranges). The local gain there is ``g = kp d(funnel_term)/de`` (times 4 for BD, the
   largest eigenvalue of ``S S^T``) and ``kv d(funnel_term)/de / m_min`` (with a time headway
   h, ``v_d`` falls as ``v`` rises: about ``1 + h g`` times more, reported as a warning, since
   the linear estimate there was pessimistic against the simulation); a sampled first-order
   loop ``e_{k+1} = (1 - g T) e_k`` is stable for ``g T < 2`` (it overshoots beyond 1): the
   check recommends ``g T <= 1.5``, a quarter short of instability (``rate >= g / 1.5``, the
   rate it reports), warns between 1.5 and 2 (an oscillating sampled loop: the simulation
   decides) and says NO from ``g T >= 2``, where the linearised sampled loop is unstable. In
   kinematic mode the position loop closes around the vehicle's speed response: the open loop
   ``L(s) = g G(s) exp(-s tau) / s`` with ``G`` the first- or second-order response of
   ``simulation.vehicle`` and ``tau`` its ``dead_time`` plus half a tick (zero-order hold) plus
   half a sensor period when the sensor samples slower than the tick. Its **phase margin** at
   the crossover must be at least ``PHASE_MARGIN`` (45 degrees; below that the loop rings and,
   since the PPC gain grows toward the funnel edge, diverges: a NO when the vehicle has a dead
   time or a second-order response, a note for the paper's first-order vehicles, whose verdict
   the simulation gives as before). A first-order heuristic
   that ignores the dead time is not enough: a config tuned for ``motor_lag`` 0.4 has 29
   degrees on the identified ArduPilot Rover. With a first-order response the loop is also
   damped at ``zeta = 1 / (2 sqrt(g motor_lag))``; below 0.7 the check warns (overshoot).
2. **Simulation at the configured rate** over ``--seeds`` vehicle draws with the configured sensor
   model: funnels held with at least ``--margin`` of their width to spare, the peak ``abs(u)``
   or ``abs(v)`` against ``limits.output``.
3. **A delay margin** (kinematic vehicles with a dead time or a second-order response): the same
   seeds once more with one input period (``simulation.sensor.rate_hz``, else the tick) of dead
   time added. The funnel gain grows toward the funnel's edges, so a loop with its phase margin
   at ``e = 0`` can still ring once a transient takes the error out to where the local gain is
   several times larger, and there one input period of delay decides. Measured on ArduPilot
   Rover SITL (issue 18): the path delay of a streamed input varies by about a period (stream
   intervals 40/60 ms, rangefinder latency 22-82 ms p10-p90), and the shipped 2-follower design
   held in simulation with the fitted 0.12 s but lost follower 2's funnel on SITL. A funnel lost
   there, or any other criterion failed there, is a NO: the design would meet them only with
   exactly the modelled delay.
4. **String stability** (the same vehicles, two or more followers): the spacing errors after
   ``t_s`` must not grow down the string, neither their peaks nor their energy
   (:mod:`ppc_embedded.sim.metrics`: ``amplification_inf`` and ``amplification_l2``), as the
   definition has it (Ploeg et al. 2014: ``||e_i|| <= ||e_{i-1}||``), within
   ``STRING_GROWTH`` for the sensor noise: these followers are one vehicle model (the metrics'
   10% tolerance is for the paper's heterogeneous vehicles). On SITL the designs that passed 1 and 2
   followers and failed with 4 were the string-amplifying ones (issue 18: followers 3 and 4 lost
   their funnels; with the 60-degree loop at e = 0 the simulated peaks grew 0.27 -> 0.51 m).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ppc_embedded.config import PlatoonConfig, load_config
from ppc_embedded.law import funnel_term
from ppc_embedded.sim.models import make_leader
from ppc_embedded.sim.scenario import SimulationSpec, VehicleSpec, simulation_spec

__all__ = [
    "CheckReport",
    "LoopEstimate",
    "add_arguments",
    "carried_share",
    "check_config",
    "delay_margin_runs",
    "delayed_or_resonant",
    "estimate_loops",
    "loop_delay",
    "phase_margin",
    "realistic",
    "required_force",
    "run",
    "run_problems",
    "simulate_seeds",
    "string_amplifies",
]

CLEAN_LOOP = 1.5  # g T recommended for a sampled first-order loop
UNSTABLE_LOOP = 2.0  # g T at which that loop is unstable: a NO
PHASE_MARGIN = 45.0  # degrees: the least a kinematic position loop may have
STRING_GROWTH = 0.02  # the spacing errors may grow this much down the string (sensor noise)


def loop_delay(spec: SimulationSpec, rate_hz: float) -> float:
    """Dead time of the position loop [s]: the vehicle's, half a tick of zero-order hold, and
    half a sensor period when the sensor samples slower than the tick."""
    sensor = spec.sensor.rate_hz
    slow_sensor = 0.5 / sensor if sensor is not None and sensor < rate_hz else 0.0
    return spec.vehicle.dead_time + 0.5 / rate_hz + slow_sensor


def delayed_or_resonant(vehicle: VehicleSpec) -> bool:
    """A dead time or a second-order response: the phase margin decides (without them the
    first-order loop cannot lose its phase in continuous time and the simulation decides)."""
    return vehicle.dead_time > 0 or vehicle.response == "second"


def speed_frequency_response(vehicle: VehicleSpec, omega: np.ndarray) -> np.ndarray:
    """G(j omega) of a kinematic vehicle's speed response, without its dead time."""
    s = 1j * omega
    if vehicle.response == "second":
        wn, zeta = vehicle.natural_frequency, vehicle.damping
        return wn * wn * (1 + vehicle.lead_time * s) / (s * s + 2 * zeta * wn * s + wn * wn)
    return 1.0 / (1.0 + vehicle.motor_lag * s)


def phase_margin(gain: float, vehicle: VehicleSpec, delay: float) -> tuple[float, float]:
    """(phase margin [deg], crossover [rad/s]) of ``L(s) = gain G(s) exp(-s delay) / s``."""
    if not math.isfinite(gain):
        return -math.inf, math.nan
    omega = np.logspace(-4, 4, 8001)
    loop = gain * speed_frequency_response(vehicle, omega) / (1j * omega)
    phase = np.unwrap(np.angle(loop)) - omega * delay
    above = np.nonzero(np.abs(loop) >= 1.0)[0]
    if not above.size:
        return math.inf, math.nan
    k = above[-1]  # the last crossover decides
    return 180.0 + math.degrees(phase[k]), float(omega[k])


@dataclass(frozen=True)
class LoopEstimate:
    stage: str
    gain: float  # 1/s, local loop gain at the operating point
    operating_fraction: float  # |xi| at the operating point as a fraction of the funnel edge
    required_rate: float  # Hz
    note: str = ""
    phase_margin: float = math.nan  # degrees (kinematic position loop)


@dataclass
class CheckReport:
    config: str
    rate_hz: float
    loops: list[LoopEstimate]
    required_rate: float
    simulated: list[dict] = field(default_factory=list)
    delayed: list[dict] = field(default_factory=list)  # the same seeds with the delay margin
    reasons: list[str] = field(default_factory=list)  # why not: any one makes the verdict NO
    warnings: list[str] = field(default_factory=list)  # worth knowing, not a NO

    @property
    def ok(self) -> bool:
        return not self.reasons

    def as_dict(self) -> dict:
        return {
            "config": self.config,
            "ok": self.ok,
            "rate_hz": self.rate_hz,
            "required_rate_hz": self.required_rate,
            "loops": [dataclasses.asdict(loop) for loop in self.loops],
            "simulated": self.simulated,
            "delay_margin": self.delayed,
            "reasons": self.reasons,
            "warnings": self.warnings,
        }

    def format(self) -> str:
        lines = [f"{self.config} at {self.rate_hz:g} Hz"]
        for loop in self.loops:
            lines.append(
                f"  {loop.stage:9s} loop gain {loop.gain:10.4g} 1/s at "
                f"{100 * loop.operating_fraction:5.1f}% of its funnel -> needs >= "
                f"{loop.required_rate:8.4g} Hz {loop.note}"
            )
        for run in self.simulated:
            lines.append(
                f"  seed {run['seed']}: funnels {'held' if run['held'] else 'LOST'}, closest "
                f"{100 * run['margin']:.1f}% of the width from an edge"
                + (
                    ""
                    if run["first_violation"] is None
                    else f", first lost at {run['first_violation']:.3f} s"
                )
                + f", peak |output| {run['peak']:.4g} (saturated "
                f"{100 * run['saturated']:.2f}% of ticks)"
            )
        for run in self.delayed:
            lines.append(
                f"  seed {run['seed']} with {1000 * run['added_delay']:.0f} ms more dead time: "
                f"funnels {'held' if run['held'] else 'LOST'}, closest "
                f"{100 * run['margin']:.1f}%, gaps {run['min_gap']:.3f}..{run['max_gap']:.3f} m"
            )
        lines.append("verdict: " + ("OK" if self.ok else "NO"))
        lines += [f"  - {reason}" for reason in self.reasons]
        lines += [f"  note: {warning}" for warning in self.warnings]
        return "\n".join(lines)


def operating_point(
    target: float, rho: float, m_lower: float, m_upper: float, edge: float
) -> float:
    """xi in [0, edge) with funnel_term(xi) = target (funnel_term rises monotonically), or nan."""
    if funnel_term(edge, rho, m_lower, m_upper) < target:
        return math.nan
    low, high = 0.0, edge
    for _ in range(200):
        mid = 0.5 * (low + high)
        if funnel_term(mid, rho, m_lower, m_upper) < target:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def funnel_slope(xi: float, rho: float, m_lower: float, m_upper: float) -> float:
    """d funnel_term / d e = (1/rho) d funnel_term / d xi (central difference)."""
    h = 1e-7 * max(m_lower, m_upper)
    return (
        (funnel_term(xi + h, rho, m_lower, m_upper) - funnel_term(xi - h, rho, m_lower, m_upper))
        / (2 * h)
        / rho
    )


def carried_share(config: PlatoonConfig) -> float:
    """The share of the leader's speed the funnel term must produce: what the ``cooperative:``
    speed feed-forward (leader and predecessor weights) does not already send."""
    cooperation = config.cooperation
    if cooperation is None:
        return 1.0
    return 1.0 - cooperation.leader_speed_weight - cooperation.predecessor_speed_weight


def leader_envelope(spec: SimulationSpec) -> tuple[float, float]:
    leader = make_leader(spec.leader)
    t = np.linspace(0.0, spec.duration, 4001)
    v = np.array([leader.speed(x) for x in t])
    return float(np.abs(v).max()), float(np.abs(np.diff(v) / np.diff(t)).max())


def required_force(spec: SimulationSpec, v_top: float, a_top: float) -> float:
    """Force the heaviest vehicle needs at top speed and acceleration against the largest
    disturbance (eq. nonlinear_dynamics with the ``simulation.vehicle`` ranges)."""
    vehicle = spec.vehicle
    return (
        vehicle.mass[1] * a_top
        + vehicle.drag_linear * v_top
        + vehicle.drag_quadratic * v_top**2
        + vehicle.disturbance_amplitude[1]
    )


def estimate_loops(
    config: PlatoonConfig, spec: SimulationSpec | None = None
) -> tuple[list[LoopEstimate], list[str]]:
    """The local loop gains at the steady operating point, the rates they need, and notes on the
    design that no tick rate changes (warnings, not a NO)."""
    spec = spec or simulation_spec(config)
    v_top, a_top = leader_envelope(spec)
    inside = 1.0 - config.guards.funnel_clamp
    coupling = 4.0 if config.architecture == "bd" else 1.0
    carried = (config.vehicles if config.architecture == "bd" else 1) * carried_share(config)
    loops = []
    problems = []
    cooperation = config.cooperation
    if cooperation is not None and cooperation.needs_distance:
        problems.append(
            "the relayed distance error (cooperative.leader_distance_weight "
            f"{cooperation.leader_distance_weight:g}) enters the position funnel as the "
            "predecessor's "
            "signal, brought to now by odometry: no loop gain of this vehicle, so not in the "
            "linear estimate; how it travels along the string (V2V delay and loss: "
            "simulation.v2v) only the simulation shows"
        )
    position = None
    for i, funnel in enumerate(config.funnels):
        kp = config.kp[i]
        edge = inside * funnel.m_upper
        xi = operating_point(
            carried * v_top / kp, funnel.floor, funnel.m_lower, funnel.m_upper, edge
        )
        if math.isnan(xi):
            position = LoopEstimate(
                "position",
                math.inf,
                1.0,
                math.inf,
                f"(vehicle {i + 1} cannot reach {v_top:.3g} m/s inside its "
                "funnel: kp or rho_inf too small)",
            )
            break
        gain = coupling * kp * funnel_slope(xi, funnel.floor, funnel.m_lower, funnel.m_upper)
        if position is None or gain > position.gain:
            position = LoopEstimate("position", gain, xi / funnel.m_upper, gain / CLEAN_LOOP)
    loops.append(position)
    position_gain = position.gain
    if config.mode == "kinematic":
        vehicle = spec.vehicle
        margin, crossover = phase_margin(position_gain, vehicle, loop_delay(spec, config.rate_hz))
        loops[0] = dataclasses.replace(
            position,
            phase_margin=margin,
            note=(
                f"(phase margin {margin:.0f} deg at {crossover:.3g} rad/s against "
                f"{1000 * loop_delay(spec, config.rate_hz):.0f} ms dead time and the "
                f"{vehicle.response}-order speed response)"
            ),
        )
        lag = vehicle.motor_lag
        damping = 1.0 / (2.0 * math.sqrt(position_gain * lag))
        if vehicle.response == "first" and damping < 0.7:
            problems.append(
                f"the position loop ({position_gain:.3g} 1/s) against the vehicles' speed "
                f"response (motor_lag {lag:g} s) is damped at zeta = {damping:.2f} (< 0.7: "
                "overshoot; zeta = 1 / (2 sqrt(gain * motor_lag)))"
            )
        return loops, problems
    vehicle = spec.vehicle
    v_force = required_force(spec, v_top, a_top)
    vf = config.velocity_funnel
    kv = min(config.kv)
    xi = operating_point(v_force / kv, vf.c, 1.0, 1.0, inside)
    if math.isnan(xi):
        loops.append(
            LoopEstimate(
                "velocity",
                math.inf,
                1.0,
                math.inf,
                f"(kv too small to produce {v_force:.4g} N inside the velocity funnel)",
            )
        )
        return loops, problems
    gain = max(config.kv) * funnel_slope(xi, vf.c, 1.0, 1.0) / vehicle.mass[0]
    loops.append(
        LoopEstimate(
            "velocity",
            gain,
            xi,
            gain / CLEAN_LOOP,
            f"(force {v_force:.4g} N for the heaviest vehicle)",
        )
    )
    if config.ki:  # u = funnel term + I, I' = -ki e_v: a PI zero at ki / (local force gain)
        zero = config.ki / (max(config.kv) * funnel_slope(xi, vf.c, 1.0, 1.0))
        problems.append(
            f"integral action (gains.ki {config.ki:g} N/m): its zero at ki / (kv d term / d e_v) = "
            f"{zero:.3g} 1/s, {gain / zero:.3g}x below the velocity loop's gain above, so it "
            "leaves the sampled loop's g T as estimated (not in the estimate; the clamp "
            f"limits.integral = {config.integral_limit:g} N bounds it)"
        )
    headway = config.headway
    if headway:  # e_p = gap - d_0 - h v: v_d falls as v rises, so d e_v / d v = 1 + h g_p
        factor = 1.0 + headway * position_gain
        problems.append(
            f"time headway {headway:g} s: the velocity loop's local gain is about {factor:.3g}x "
            f"the estimate above (1 + h x the position loop gain), g T = "
            f"{factor * gain / config.rate_hz:.3g} at {config.rate_hz:g} Hz; the linear estimate "
            "at this operating point is not the verdict, the simulation decides"
        )
    return loops, problems


def simulate_seed(job: tuple) -> dict:
    from ppc_embedded.sim.engine import simulate

    config, spec, seed = job
    m = simulate(config, dataclasses.replace(spec, seed=seed), record_hz=10.0).metrics
    amplification = max(float(m.amplification_inf), float(m.amplification_l2))  # NaN: too short
    first = np.nanmin(m.first_violation) if not m.funnel_held.all() else None
    return {
        "seed": seed,
        "held": bool(m.funnel_held.all()),
        "margin": float(m.position_margin.min()),
        "first_violation": None if first is None else float(first),
        "peak": float(m.max_abs_output.max()),
        "saturated": float(m.saturated_fraction.max()),
        "min_gap": float(m.min_gap.min()),
        "max_gap": float(m.max_gap.max()),
        "amplification": None if math.isnan(amplification) else amplification,
    }


def simulate_seeds(
    config: PlatoonConfig,
    spec: SimulationSpec,
    seeds: int,
    jobs: int = 1,
    scheduler: str | None = None,
) -> list[dict]:
    """:func:`simulate_seed` for seeds ``spec.seed .. spec.seed + seeds - 1``: in this process
    (``jobs <= 1``), else on Dask (:func:`ppc_embedded.sim.runner.run_many`: a LocalCluster of
    ``jobs`` workers, or ``scheduler``)."""
    work = [(config, spec, spec.seed + k) for k in range(seeds)]
    if jobs <= 1 and scheduler is None:
        return [simulate_seed(job) for job in work]
    from ppc_embedded.sim.runner import run_many, values_or_raise

    results = run_many(simulate_seed, work, scheduler=scheduler, workers=jobs, progress=False)
    return values_or_raise(results, lambda index: f"seed {work[index][2]}")


def input_period(spec: SimulationSpec, rate_hz: float) -> float:
    """One period of the slower of the range sensor and the tick [s]: the delay margin."""
    sensor = spec.sensor.rate_hz
    return 1.0 / min(rate_hz, sensor) if sensor is not None else 1.0 / rate_hz


def run_problems(
    config: PlatoonConfig, spec: SimulationSpec, run: dict, margin: float
) -> list[str]:
    """Why one simulated seed (or its delay-margin run, ``added_delay``) makes the verdict NO."""
    added = run.get("added_delay", 0.0)
    where = (
        f"seed {run['seed']}"
        if not added
        else f"seed {run['seed']} with {1000 * added:.0f} ms more dead time "
        f"({1000 * (spec.vehicle.dead_time + added):.0f} ms, the delay margin)"
    )
    problems = []
    if not run["held"]:
        problems.append(
            f"{where}: funnel lost at t = {run['first_violation']:.3f} s in simulation at "
            f"{config.rate_hz:g} Hz"
        )
    elif run["margin"] < margin:
        problems.append(
            f"{where}: funnel margin {100 * run['margin']:.1f}% < required {100 * margin:.0f}% "
            "under the configured sensor noise"
        )
    if run["min_gap"] <= config.collision_gap or run["max_gap"] >= config.connectivity_gap:
        problems.append(f"{where}: gap limits violated")
    if string_amplifies(config, spec, run):
        problems.append(
            f"{where}: string-unstable: the spacing errors grow down the string "
            f"(x {run['amplification']:.3g} > 1 + {STRING_GROWTH:g}); on a real autopilot the "
            "tail loses its funnels first (lower kp)"
        )
    return problems


def realistic(config: PlatoonConfig, spec: SimulationSpec) -> bool:
    """Kinematic vehicles with a dead time or a second-order response: where the phase margin,
    the delay margin and string stability decide (the paper's vehicles keep their verdicts)."""
    return config.mode == "kinematic" and delayed_or_resonant(spec.vehicle)


def string_amplifies(config: PlatoonConfig, spec: SimulationSpec, run: dict) -> bool:
    """A run whose peak spacing errors grow down the string (module doc, 4)."""
    growth = run["amplification"]  # None: no tick after t_s, nothing to judge
    return realistic(config, spec) and config.vehicles > 1 and (growth or 1.0) > 1 + STRING_GROWTH


def delay_margin_runs(
    config: PlatoonConfig,
    spec: SimulationSpec,
    seeds: int,
    jobs: int = 1,
    scheduler: str | None = None,
) -> list[dict]:
    """:func:`simulate_seeds` with one :func:`input_period` more dead time (module doc, 3), for
    kinematic vehicles with a dead time or a second-order response; [] for the others."""
    if not realistic(config, spec):
        return []
    added = input_period(spec, config.rate_hz)
    vehicle = dataclasses.replace(spec.vehicle, dead_time=spec.vehicle.dead_time + added)
    runs = simulate_seeds(
        config, dataclasses.replace(spec, vehicle=vehicle), seeds, jobs, scheduler
    )
    return [{**run, "added_delay": added} for run in runs]


def check_config(
    config: PlatoonConfig,
    *,
    seeds: int = 3,
    margin: float = 0.05,
    duration: float | None = None,
    simulate: bool = True,
    jobs: int = 1,
    scheduler: str | None = None,
) -> CheckReport:
    """Estimate and (optionally) simulate ``config`` at its ``rate_hz``; see the module doc."""
    spec = simulation_spec(config)
    if duration is not None:
        spec = dataclasses.replace(spec, duration=duration)
    loops, problems = estimate_loops(config, spec)
    required = max(loop.required_rate for loop in loops)
    report = CheckReport(config.source, config.rate_hz, loops, required, warnings=problems)
    for loop in loops:
        g_t = loop.gain / config.rate_hz
        if g_t >= UNSTABLE_LOOP:
            report.reasons.append(
                f"{loop.stage} loop: needs about {loop.required_rate:.4g} Hz, configured "
                f"{config.rate_hz:g} Hz {loop.note}".rstrip()
            )
        elif g_t > CLEAN_LOOP:
            report.warnings.append(
                f"{loop.stage} loop: g T = {g_t:.2f} at {config.rate_hz:g} Hz, between the "
                f"recommended {CLEAN_LOOP:g} and the unstable {UNSTABLE_LOOP:g}: an oscillating "
                f"sampled loop ({loop.required_rate:.4g} Hz recommended); the simulation decides"
            )
        if loop.phase_margin < PHASE_MARGIN:
            decisive = delayed_or_resonant(spec.vehicle)
            (report.reasons if decisive else report.warnings).append(
                f"{loop.stage} loop: phase margin {loop.phase_margin:.0f} deg < "
                f"{PHASE_MARGIN:g} deg against the vehicles' dead time and speed response "
                "(simulation.vehicle): it rings and loses the funnel; lower kp or widen rho_inf"
            )
    if simulate:
        report.simulated = simulate_seeds(config, spec, seeds, jobs, scheduler)
        report.delayed = delay_margin_runs(config, spec, seeds, jobs, scheduler)
        for run in report.simulated + report.delayed:
            report.reasons += run_problems(config, spec, run, margin)
        peak = max((run["peak"] for run in report.simulated), default=0.0)
        saturated = max((run["saturated"] for run in report.simulated), default=0.0)
        if saturated > 0:
            note = (
                f"the output reaches limits.output = {config.output_limit:g} {config.unit} on "
                f"up to {100 * saturated:.2f}% of the ticks; while it does, the prescribed "
                "performance is not guaranteed (Status.SATURATED)"
            )
            held = all(run["held"] for run in report.simulated)
            (report.warnings if held else report.reasons).append(
                note + ("" if held else ", and the funnel was lost")
            )
        if not math.isfinite(config.output_limit):
            report.warnings.append(
                f"no actuator limit configured (limits.output); the peak asked for is "
                f"{peak:.4g} {config.unit}"
            )
    return report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config")
    parser.add_argument("--rate", type=float, help="check at this tick rate instead [Hz]")
    parser.add_argument("--seeds", type=int, default=3, help="vehicle draws to simulate")
    parser.add_argument(
        "--margin", type=float, default=0.05, help="required funnel margin (fraction of the width)"
    )
    parser.add_argument("--duration", type=float, help="simulated time [s] (default: config)")
    parser.add_argument("--no-sim", action="store_true", help="estimate only")
    parser.add_argument("--jobs", type=int, default=2, help="Dask workers on this machine")
    parser.add_argument(
        "--scheduler", help="run the seeds on this Dask scheduler (tcp://HOST:PORT)"
    )
    parser.add_argument(
        "--record",
        type=Path,
        help="verdict record to write (default: NAME.verdict.json beside the config; only when "
        "the config is checked as it is: no --rate, --duration or --no-sim)",
    )
    parser.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if args.rate:
        config = config.replace(rate_hz=args.rate)
    report = check_config(
        config,
        seeds=args.seeds,
        margin=args.margin,
        duration=args.duration,
        simulate=not args.no_sim,
        jobs=args.jobs,
        scheduler=args.scheduler,
    )
    print(json.dumps(report.as_dict(), indent=2) if args.json else report.format())
    as_is = not (args.rate or args.duration or args.no_sim)
    if args.record is not None or as_is:
        print(f"verdict record: {record_report(config, report, args.record)}")
    return 0 if report.ok else 1


def record_report(config: PlatoonConfig, report: CheckReport, path: Path | None = None) -> Path:
    """The start-up record (:mod:`ppc_embedded.verdict`) of a simulated check of ``config``."""
    from ppc_embedded.verdict import write_verdict

    runs = report.simulated
    return write_verdict(
        config,
        ok=report.ok,
        rate_hz=config.rate_hz,
        margins=[run["margin"] for run in runs],
        seeds=[run["seed"] for run in runs],
        evidence=f"ppc check, {len(runs)} seeds"
        + (f" (+ {len(report.delayed)} with the delay margin)" if report.delayed else ""),
        path=path,
    )
