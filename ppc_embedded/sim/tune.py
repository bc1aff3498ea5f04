"""``ppc tune CONFIG --rate HZ``: gains and funnels that keep the prescribed performance at HZ.

The documented search:

1. **Design rules** (the loop-gain model of :mod:`ppc_embedded.sim.check`). For a candidate
   steady-state bound ``rho_inf``: ``kp`` puts the steady operating point (the leader's top speed,
   times N for BD's first follower) at ``Rules.operating`` of the funnel; in dynamic mode ``c``
   (the velocity funnel's floor) and ``kv`` put the force for top speed, top acceleration and the
   largest disturbance of the heaviest vehicle at ``Rules.velocity_operating`` of the velocity
   funnel, with ``c`` the smallest value whose loop gain stays within ``Rules.velocity_share`` of
   the tick rate. The position loop should stay within ``Rules.position_share`` of the rate and
   below half of the velocity loop (a rule the simulation may overrule)
   (kinematic: ``gain * motor_lag <= 0.5`` for a first-order response, and a phase margin of
   at least ``TUNE_PHASE_MARGIN`` = 60 degrees against the vehicle's dead time and speed
   response, :func:`ppc_embedded.sim.check.phase_margin`, when the vehicle has a dead time or a
   second-order response; below check's 45 degrees a candidate is not even simulated). The
   smallest ``rho_inf`` meeting these rules is found by bisection. With a ``cooperative:``
   speed feed-forward the funnel term carries only the rest of the leader's speed
   (:func:`~ppc_embedded.sim.check.carried_share`); when the feed-forward carries all of it,
   ``kp`` gives (kinematic) the fastest position loop the rules allow at ``e = 0`` or
   (dynamic) a position loop ``CASCADE`` times slower than the velocity loop at ``e = 0``, and
   ``rho_inf`` starts at ``NOISE_FUNNEL`` sensor-noise deviations and no lower than the
   config's own (the rules do not bound it then; the simulation does). Three sets of shares
   (``RULE_LEVELS``, from aggressive to conservative) are tried and the passing design with
   the smallest ``rho_inf`` wins. A kinematic design whose feed-forward carries the leader's
   whole speed tries instead the fastest loop the rules allow, then ``FEEDFORWARD_LEVELS`` of it
   (steps of 1/sqrt 2, the same rule of the smallest ``rho_inf``; a tie goes to the faster
   loop): the funnel gain grows toward the funnel's edges, so the loop at ``e = 0`` must leave
   room for the transients (measured on ArduPilot Rover SITL, issue 18: the 60-degree loop lost
   follower 2's funnel).
2. **Evidence by simulation** at the tick rate over ``--seeds`` vehicle draws, with the sensor
   noise: funnels held with ``--margin`` to spare, outputs within ``--u-max``/``--v-max``, gaps
   within limits, and held again with the delay margin of ``ppc check``
   (:func:`~ppc_embedded.sim.check.delay_margin_runs`). Failing candidates get a wider
   ``rho_inf`` (x 1.5) until one passes, then bisection tightens it again (``--refine``
   steps). Seeds run in parallel over the cores.
3. The result is written as YAML with the evidence (margins, peaks, the rule values) as
   comments, or the tool says which constraint made the spec infeasible.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import yaml

from ppc_embedded.config import PlatoonConfig, load_config, parse_config
from ppc_embedded.law import funnel_term
from ppc_embedded.sim.check import (
    PHASE_MARGIN,
    carried_share,
    delay_margin_runs,
    delayed_or_resonant,
    funnel_slope,
    leader_envelope,
    loop_delay,
    phase_margin,
    required_force,
    run_problems,
    simulate_seeds,
)
from ppc_embedded.sim.scenario import simulation_spec, with_sensor
from ppc_embedded.verdict import write_verdict

__all__ = ["FEEDFORWARD_LEVELS", "Candidate", "add_arguments", "design", "run", "tune"]

TUNE_PHASE_MARGIN = PHASE_MARGIN + 15.0  # degrees: what tune designs for (check accepts 45)
NOISE_FUNNEL = 5.0  # with full feed-forward: rho_inf of at least this many noise deviations
# dynamic mode with full feed-forward: position loop this many times slower than the velocity
# loop (cascade separation; config/large_pf_100hz.yaml's hand design: 5 1/s at e = 0, a faster
# position loop amplified along the string, docs/large-platoons.md)
CASCADE = 10.0


@dataclasses.dataclass(frozen=True)
class Rules:
    operating: float = 0.5  # position stage: steady operating point / funnel edge
    position_share: float = 0.5  # position loop gain <= this * rate
    velocity_share: float = 0.5  # velocity loop gain <= this * rate
    velocity_operating: float = 0.5  # velocity stage: worst-case force at this / funnel edge
    gain_scale: float = 1.0  # kinematic, full feed-forward: share of the fastest loop at e = 0


# tried in this order; the one that passes with the smallest rho_inf wins
RULE_LEVELS = (
    Rules(0.5, 0.5, 0.5, 0.3),
    Rules(0.5, 0.5, 0.5, 0.5),
    Rules(0.5, 0.25, 0.25, 0.3),
)
# kinematic, the leader's speed fed forward whole: the loop at e = 0, from the fastest the rules
# allow down in steps of 1/sqrt 2 (the passing one with the smallest rho_inf wins)
FEEDFORWARD_LEVELS = tuple(Rules(gain_scale=2.0 ** (-k / 2)) for k in range(4))


@dataclasses.dataclass
class Candidate:
    rho_inf: float
    kp: float
    kv: float | None = None
    c: float | None = None
    position_gain: float = math.nan
    velocity_gain: float = math.nan
    scale: float = 1.0  # Rules.gain_scale it was designed with
    problem: str = ""  # a hard constraint fails: no gains at all
    warning: str = ""  # a design rule fails: the simulation decides

    @property
    def feasible(self) -> bool:
        return not self.problem


def _with(config: PlatoonConfig, candidate: Candidate, rate: float, limit: float | None):
    config = config.replace(rate_hz=rate)
    config = config.replace("funnel", rho_inf=candidate.rho_inf)
    config = config.replace("gains", kp=candidate.kp, kv=candidate.kv or config.kv[0])
    if candidate.c is not None:
        config = config.replace("velocity_funnel", c=candidate.c)
    if limit is not None:
        config = config.replace("limits", output=limit)
    raw = dict(config.raw)
    raw.pop("vehicles", None)  # per-vehicle gain overrides would defeat the tuning
    return parse_config(raw, config.source)


def _fastest_position_gain(spec, rate: float, rules: Rules) -> float:
    """The largest kinematic position loop gain [1/s] the rules allow: ``position_share`` of the
    rate, ``gain * motor_lag <= 0.5`` (first order), ``TUNE_PHASE_MARGIN`` (bisection)."""
    vehicle = spec.vehicle
    high = rules.position_share * rate
    if vehicle.response == "first":
        high = min(high, 0.5 / vehicle.motor_lag)
    if not delayed_or_resonant(vehicle):
        return high
    delay = loop_delay(spec, rate)
    low = 0.0
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (
            (mid, high) if phase_margin(mid, vehicle, delay)[0] >= TUNE_PHASE_MARGIN else (low, mid)
        )
    return low


def design(
    config: PlatoonConfig,
    rate: float,
    rho_inf: float,
    u_max: float | None,
    rules: Rules = RULE_LEVELS[0],
) -> Candidate:
    """Apply the design rules for one ``rho_inf`` (same funnel shape for every vehicle)."""
    spec = simulation_spec(config)
    v_top, a_top = leader_envelope(spec)
    funnel = config.funnels[0]
    m_lower, m_upper = funnel.m_lower, funnel.m_upper
    if not 0 < rho_inf < max(m_lower, m_upper):
        return Candidate(rho_inf, math.nan, problem="rho_inf outside (0, max M)")
    floor = rho_inf / max(m_lower, m_upper)
    carried = config.vehicles if config.architecture == "bd" else 1
    coupling = 4.0 if config.architecture == "bd" else 1.0
    share = carried_share(config)
    if share <= 0 and config.mode == "kinematic":  # feed-forward carries the leader's speed
        position_gain = rules.gain_scale * _fastest_position_gain(spec, rate, rules)
        kp = position_gain / (coupling * funnel_slope(0.0, floor, m_lower, m_upper))
        candidate = Candidate(rho_inf, kp, position_gain=position_gain, scale=rules.gain_scale)
        if rho_inf < NOISE_FUNNEL * spec.sensor.noise:
            candidate.warning = f"rho_inf < {NOISE_FUNNEL:g} sensor noise deviations"
        return candidate
    xi = rules.operating * m_upper
    if share > 0:
        kp = carried * share * v_top / funnel_term(xi, floor, m_lower, m_upper)
        position_gain = coupling * kp * funnel_slope(xi, floor, m_lower, m_upper)
    else:  # dynamic, the feed-forward carries the leader's speed: kp from the velocity loop
        kp = position_gain = math.nan
    candidate = Candidate(rho_inf, kp, position_gain=position_gain)
    if config.mode == "kinematic":
        vehicle = spec.vehicle
        margin, _ = phase_margin(position_gain, vehicle, loop_delay(spec, rate))
        if margin < PHASE_MARGIN and delayed_or_resonant(vehicle):  # ppc check would say NO
            candidate.problem = f"phase margin {margin:.0f} deg < {PHASE_MARGIN:g} deg"
        elif vehicle.response == "first" and position_gain * vehicle.motor_lag > 0.5:
            candidate.warning = f"position loop {position_gain:.3g} 1/s too fast for motor_lag"
        elif margin < TUNE_PHASE_MARGIN and delayed_or_resonant(vehicle):
            candidate.warning = (
                f"position loop {position_gain:.3g} 1/s: phase margin {margin:.0f} deg < "
                f"{TUNE_PHASE_MARGIN:g} deg against the vehicle's dead time and response"
            )
        elif position_gain > rules.position_share * rate:
            candidate.warning = f"position loop {position_gain:.3g} 1/s too fast for {rate:g} Hz"
        return candidate
    vehicle = spec.vehicle
    force = required_force(spec, v_top, a_top)
    if u_max is not None and force >= u_max:
        candidate.problem = (
            f"the vehicles need {force:.4g} N (top speed, acceleration and disturbance of the "
            f"heaviest) but u_max = {u_max:g} N"
        )
        return candidate

    def velocity_gain(c: float) -> tuple[float, float]:
        x = rules.velocity_operating
        kv = force / funnel_term(x, c, 1.0, 1.0)
        return kv, kv * funnel_slope(x, c, 1.0, 1.0) / vehicle.mass[0]

    low, high = 1e-3, 1e3  # velocity loop gain falls as 1/c: bisect on log c
    if velocity_gain(high)[1] > rules.velocity_share * rate:
        candidate.problem = "no velocity funnel keeps the velocity loop slow enough"
        return candidate
    for _ in range(100):
        mid = math.sqrt(low * high)
        if velocity_gain(mid)[1] > rules.velocity_share * rate:
            low = mid
        else:
            high = mid
    candidate.c = high
    candidate.kv, candidate.velocity_gain = velocity_gain(high)
    if share <= 0:  # the position loop only corrects: CASCADE x slower, at e = 0
        position_gain = min(rules.position_share * rate, candidate.velocity_gain / CASCADE)
        candidate.position_gain = position_gain
        candidate.kp = position_gain / (coupling * funnel_slope(0.0, floor, m_lower, m_upper))
    if position_gain > rules.position_share * rate:
        candidate.warning = f"position loop {position_gain:.3g} 1/s too fast for {rate:g} Hz"
    elif position_gain > candidate.velocity_gain / 2:
        candidate.warning = "position loop not 2x slower than the velocity loop"
    return candidate


def _smallest_designable(config, rate, u_max, rules: Rules) -> Candidate:
    funnel = config.funnels[0]
    top = max(funnel.m_lower, funnel.m_upper) * 0.999
    best = design(config, rate, top, u_max, rules)
    if not best.feasible:
        return best
    low, high = top * 1e-6, top  # the position gain falls as rho_inf grows
    for _ in range(60):
        mid = math.sqrt(low * high)
        trial = design(config, rate, mid, u_max, rules)
        if trial.feasible and not trial.warning:
            high = mid
        else:
            low = mid
    return design(config, rate, high, u_max, rules)


def _growth(runs: list[dict]) -> float:
    """The largest string amplification of the runs (NaN: too short to tell)."""
    values = [r["amplification"] for r in runs if r["amplification"] is not None]
    return max(values, default=math.nan)


def _passes(config, runs, margin) -> bool:
    """``ppc check``'s rules for the simulated seeds (and their delay-margin runs): funnels held
    with the margin (with the actuator limit applied), gaps within limits, no string
    amplification."""
    spec = simulation_spec(config)
    return not any(run_problems(config, spec, run, margin) for run in runs)


def tune(
    config: PlatoonConfig,
    rate: float,
    *,
    limit: float | None = None,
    noise: float | None = None,
    margin: float = 0.05,
    seeds: int = 3,
    refine: int = 4,
    jobs: int = 2,
    scheduler: str | None = None,
    log=print,
) -> tuple[PlatoonConfig | None, list[dict], Candidate]:
    """Search as in the module doc; returns (config or None if infeasible, evidence, design).

    The seed simulations run on Dask (one LocalCluster of ``jobs`` workers for the whole search,
    or ``scheduler``), in this process for ``jobs <= 1``.
    """
    from ppc_embedded.sim.runner import shared_scheduler

    if noise is not None:
        config = with_sensor(config, noise=noise)
    best = None
    feedforward = config.mode == "kinematic" and carried_share(config) <= 0
    with shared_scheduler(jobs, scheduler) as address:
        for rules in FEEDFORWARD_LEVELS if feedforward else RULE_LEVELS:
            found = _search(config, rate, rules, limit, margin, seeds, refine, jobs, address, log)
            if found[0] is not None and (best is None or found[2].rho_inf < best[2].rho_inf):
                best = found
            elif best is None:
                failure = found
    return best if best is not None else failure


def _search(config, rate, rules, limit, margin, seeds, refine, jobs, scheduler, log):
    """The rho_inf search of the module doc for one set of design rules."""
    candidate = _smallest_designable(config, rate, limit, rules)
    if not candidate.feasible:
        return None, [], candidate
    m_max = max(config.funnels[0].m_lower, config.funnels[0].m_upper)

    def attempt(rho: float):
        trial = design(config, rate, rho, limit, rules)
        if not trial.feasible:
            return trial, None, []
        tuned = _with(config, trial, rate, limit)
        spec = simulation_spec(tuned)
        runs = simulate_seeds(tuned, spec, seeds, jobs, scheduler)
        nominal = _passes(tuned, runs, margin)  # the delay margin only for a passing design
        delayed = delay_margin_runs(tuned, spec, seeds, jobs, scheduler) if nominal else []
        ok = nominal and _passes(tuned, delayed, margin)
        level = "" if rules.gain_scale == 1 else f"loop x {rules.gain_scale:.3g}, "
        log(
            f"  {level}rho_inf = {rho:.4g} m: {'pass' if ok else 'fail'} (closest "
            f"{min(r['margin'] for r in runs):.3f}, peak {max(r['peak'] for r in runs):.4g}, "
            f"string x {_growth(runs):.3g}"
            + (
                f"; delay margin: closest {min(r['margin'] for r in delayed):.3f}, string x "
                f"{_growth(delayed):.3g}"
                if delayed
                else ""
            )
            + ")"
        )
        return trial, (tuned if ok else None), runs

    rho, passing = candidate.rho_inf, None
    if carried_share(config) <= 0:  # the rules do not bound rho_inf: start at the config's
        rho = max(rho, config.funnels[0].rho_inf)
    while passing is None:  # widen until the simulation agrees
        trial, tuned, runs = attempt(rho)
        if tuned is not None:
            passing, evidence, candidate = (rho, tuned), runs, trial
        elif rho * 1.5 >= m_max:
            candidate.problem = (
                f"no rho_inf up to {rho:.4g} m keeps the funnels with margin {margin:g} "
                f"within the output limit at {rate:g} Hz"
            )
            return None, runs, candidate
        else:
            rho *= 1.5
    failing = passing[0] / 30.0  # then tighten by bisection on the simulation's verdict
    for _ in range(refine):
        rho = math.sqrt(failing * passing[0])
        trial, tuned, runs = attempt(rho)
        if tuned is not None:
            passing, evidence, candidate = (rho, tuned), runs, trial
        else:
            failing = rho
    return passing[1], evidence, candidate


def write_tuned(
    config: PlatoonConfig, evidence: list[dict], rules: Candidate, path: Path, margin: float
) -> None:
    """The tuned YAML, with what was measured as comments."""
    raw = {k: v for k, v in config.raw.items()}
    header = [
        f"# Tuned by `ppc tune` for {config.rate_hz:g} Hz from {config.source}.",
        f"# Design rules: kp = {rules.kp:.6g}, position loop {rules.position_gain:.4g} 1/s"
        + ("" if rules.scale == 1 else f" ({rules.scale:.3g} x the fastest the rules allow)")
        + (
            ""
            if rules.kv is None
            else f"; kv = {rules.kv:.6g}, c = {rules.c:.6g} m/s, velocity loop "
            f"{rules.velocity_gain:.4g} 1/s"
        ),
        f"# Evidence (simulated at {config.rate_hz:g} Hz, required margin {margin:g}):",
    ]
    for run in evidence:
        header.append(
            f"#   seed {run['seed']}: funnels {'held' if run['held'] else 'LOST'}, closest "
            f"{100 * run['margin']:.1f}% of the width from an edge, peak |output| "
            f"{run['peak']:.4g} {config.unit} (at the limit on {100 * run['saturated']:.2f}% of "
            f"ticks), gaps {run['min_gap']:.4g}..{run['max_gap']:.4g} m"
        )
    body = yaml.safe_dump(raw, sort_keys=False, default_flow_style=False)
    path.write_text("\n".join(header) + "\n" + body)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config")
    parser.add_argument("--rate", type=float, required=True, help="tick rate [Hz]")
    parser.add_argument("--u-max", type=float, help="force limit [N] (dynamic mode)")
    parser.add_argument("--v-max", type=float, help="speed command limit [m/s] (kinematic)")
    parser.add_argument("--noise", type=float, help="range sensor noise std [m]")
    parser.add_argument("--margin", type=float, default=0.05)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--refine", type=int, default=4)
    parser.add_argument("--jobs", type=int, default=2, help="Dask workers on this machine")
    parser.add_argument("--scheduler", help="run the simulations on this Dask scheduler")
    parser.add_argument("--out", type=Path, help="where to write the tuned YAML")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    limit = args.u_max if config.mode == "dynamic" else args.v_max
    if limit is None and math.isfinite(config.output_limit):
        limit = config.output_limit
    print(
        f"tuning {config.source} for {args.rate:g} Hz"
        + (f", |output| <= {limit:g} {config.unit}" if limit else "")
    )
    tuned, evidence, rules = tune(
        config,
        args.rate,
        limit=limit,
        noise=args.noise,
        margin=args.margin,
        seeds=args.seeds,
        refine=args.refine,
        jobs=args.jobs,
        scheduler=args.scheduler,
    )
    if tuned is None:
        print(f"infeasible: {rules.problem}")
        return 1
    out = args.out or Path(config.source).with_name(
        f"{Path(config.source).stem}_{args.rate:g}hz.yaml"
    )
    write_tuned(tuned, evidence, rules, out, args.margin)
    record = write_verdict(
        load_config(out),  # the record's digest is that of the file as written
        ok=True,
        rate_hz=args.rate,
        margins=[run["margin"] for run in evidence],
        seeds=[run["seed"] for run in evidence],
        evidence=f"ppc tune, {len(evidence)} seeds",
    )
    print(
        f"rho_inf = {rules.rho_inf:.4g} m, kp = {rules.kp:.4g}"
        + ("" if rules.kv is None else f", kv = {rules.kv:.4g}, c = {rules.c:.4g} m/s")
    )
    print(f"wrote {out} and its verdict record {record}")
    return 0
