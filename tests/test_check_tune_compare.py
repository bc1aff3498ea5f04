"""ppc check and ppc tune: estimates, verdicts, the search (ppc compare: test_compare.py)."""

import math
from pathlib import Path

import pytest

from ppc_embedded.cli import main
from ppc_embedded.config import load_config, parse_config
from ppc_embedded.law import funnel_term
from ppc_embedded.sim.check import (
    PHASE_MARGIN,
    STRING_GROWTH,
    check_config,
    estimate_loops,
    phase_margin,
    required_force,
)
from ppc_embedded.sim.scenario import VehicleSpec, simulation_spec
from ppc_embedded.sim.tune import FEEDFORWARD_LEVELS, RULE_LEVELS, design, tune
from tests.conftest import CONFIG


def test_loop_estimate_paper_pf(paper_pf):
    loops, notes = estimate_loops(paper_pf)
    position, velocity = loops
    assert (position.stage, velocity.stage) == ("position", "velocity")
    # at the steady state of a 25 m/s leader the PF error sits far out in its funnel
    assert 0.5 < position.operating_fraction < 0.95
    assert 1000 < position.required_rate < 5000 and 1000 < velocity.required_rate < 5000
    assert notes == []


def test_a_time_headway_is_reported_as_a_stiffer_velocity_loop():
    config = load_config(CONFIG / "headway_pf_100hz.yaml")
    loops, notes = estimate_loops(config)
    position, velocity = loops
    factor = 1.0 + config.funnels[0].headway * position.gain
    (note,) = [n for n in notes if n.startswith("time headway")]
    assert f"{factor:.3g}x" in note and f"{factor * velocity.gain / 100.0:.3g}" in note
    _, plain = estimate_loops(config.replace(headway=0.0))
    assert not [n for n in plain if n.startswith("time headway")]


def test_the_relay_and_the_integral_are_named_beside_the_estimate():
    """Neither is a loop gain of the estimate: ppc check says so, with the integral's PI zero
    (ki over the velocity loop's local force gain) against that loop's gain."""
    config = load_config(CONFIG / "large_pf_relay_100hz.yaml")
    (_, velocity), notes = estimate_loops(config)
    (relay,) = [n for n in notes if n.startswith("the relayed distance error")]
    (integral,) = [n for n in notes if n.startswith("integral action")]
    assert "leader_distance_weight 1)" in relay
    force_gain = velocity.gain * 500.0  # the lightest vehicle's mass divides the loop gain
    zero = config.ki / force_gain
    assert f"{zero:.3g} 1/s" in integral and f"{velocity.gain / zero:.3g}x" in integral
    _, plain = estimate_loops(load_config(CONFIG / "large_pf_100hz.yaml"))
    assert not [n for n in plain if n.startswith(("the relayed", "integral action"))]


def test_required_force_is_the_worst_case_of_the_model(paper_pf):
    spec = simulation_spec(paper_pf)
    # 1500 kg at 0.75 m/s^2, drag at 25 m/s (50*25 + 25*625), and the 1.5 kN disturbance
    assert required_force(spec, 25.0, 0.75) == pytest.approx(1125 + 1250 + 15625 + 1500)


def test_check_says_no_at_100_hz_and_why(paper_pf, capsys):
    assert check_config(paper_pf, simulate=False).ok  # 5 kHz: the estimate accepts it
    assert main(["check", str(CONFIG / "paper_pf.yaml"), "--rate", "100", "--no-sim"]) == 1
    out = capsys.readouterr().out
    assert "verdict: NO" in out and "velocity loop: needs about" in out


def test_check_simulation_catches_what_the_estimate_misses(robots):
    """The paper's robot gains at 50 Hz: the estimate passes, the simulation loses the funnel."""
    config = robots.replace("simulation", duration=4.0)
    assert check_config(config, simulate=False).ok
    report = check_config(config, seeds=1)
    assert not report.ok
    assert any("funnel lost" in reason for reason in report.reasons)
    assert report.simulated[0]["first_violation"] < 4.0


def test_design_puts_the_leaders_speed_at_the_operating_point(paper_pf):
    rules = RULE_LEVELS[0]
    candidate = design(paper_pf, 100.0, 1.0, 30000.0, rules)
    funnel = paper_pf.funnels[0]
    floor = 1.0 / max(funnel.m_lower, funnel.m_upper)
    v_d = candidate.kp * funnel_term(rules.operating * funnel.m_upper, floor, 3.8, 3.8)
    assert v_d == pytest.approx(25.0, rel=1e-9)
    assert candidate.velocity_gain == pytest.approx(rules.velocity_share * 100.0, rel=1e-6)
    infeasible = design(paper_pf, 100.0, 1.0, 5000.0, rules)
    assert not infeasible.feasible and "u_max" in infeasible.problem


def test_tune_output_is_accepted_by_check(robots):
    config = robots.replace("simulation", duration=5.0)
    tuned, evidence, rules = tune(
        config, 50.0, limit=0.5, noise=0.005, seeds=1, refine=1, jobs=1, log=lambda *_: None
    )
    assert tuned is not None and evidence and all(run["held"] for run in evidence)
    assert tuned.rate_hz == 50.0 and tuned.output_limit == 0.5
    assert tuned.kp[0] == pytest.approx(rules.kp)
    assert check_config(tuned, seeds=1).ok


ROVER = CONFIG / "ardupilot_rover_20hz.yaml"
DATA = Path(__file__).parent / "data"


def issue_config(vehicle: dict, n: int = 1):
    """The issue's failing config: what ``ppc tune --rate 20 --v-max 2 --noise 0.01`` made for
    ``motor_lag: 0.4`` on the rover scenario (rho_inf 0.3736 m, kp 0.08984, measured), with the
    issue's leader: accelerating to 1 m/s 2 s after the node engaged."""
    raw = load_config(ROVER).raw
    raw = {k: v for k, v in raw.items() if k != "cooperative"}
    config = parse_config(raw, str(ROVER)).replace(vehicles=n)
    config = config.replace("funnel", rho_inf=0.3736).replace("gains", kp=0.08984)
    leader = {"profile": "csv", "path": str(DATA / "leader_ramp_at_2s.csv")}
    return config.replace("simulation", vehicle=vehicle, duration=12.0, leader=leader)


def test_phase_margin_of_a_lag_and_a_dead_time():
    vehicle = VehicleSpec(motor_lag=0.4)
    margin, crossover = phase_margin(2.0, vehicle, 0.0)
    # |L| = 2 / (w sqrt(1 + 0.16 w^2)) = 1 and PM = 90 - atan(0.4 w)
    assert 2.0 / (crossover * math.hypot(1, 0.4 * crossover)) == pytest.approx(1.0, rel=1e-2)
    assert margin == pytest.approx(90 - math.degrees(math.atan(0.4 * crossover)), abs=0.1)
    delayed, same = phase_margin(2.0, vehicle, 0.2)
    assert same == crossover and delayed == pytest.approx(margin - math.degrees(0.2 * same))


def test_check_rejects_the_issue_config_on_the_identified_vehicle():
    """It passed on the first-order model it was tuned for; the identified rover says NO."""
    tuned_for = issue_config({"motor_lag": 0.4, "max_speed": 2.5})
    assert check_config(tuned_for, seeds=1).ok
    identified = issue_config(load_config(ROVER).raw["simulation"]["vehicle"])
    report = check_config(identified, seeds=1)
    assert not report.ok
    assert report.loops[0].phase_margin < PHASE_MARGIN
    assert any("phase margin" in reason for reason in report.reasons)
    assert any("funnel lost" in reason for reason in report.reasons)  # and so does simulation


def test_tune_will_not_go_below_checks_phase_margin():
    identified = issue_config(load_config(ROVER).raw["simulation"]["vehicle"])
    candidate = design(identified, 20.0, 0.3736, 2.0)
    assert not candidate.feasible and "phase margin" in candidate.problem
    tuned, _, rules = tune(identified, 20.0, limit=2.0, seeds=1, refine=1, jobs=1, log=len)
    assert tuned is None and "phase margin" in rules.problem  # no feed-forward: infeasible


def test_shipped_rover_configs_pass_check():
    """Made by ppc tune on the SITL-calibrated model (leader speed fed forward whole): the loop
    at e = 0 is FEEDFORWARD_LEVELS[3] of the fastest with 60 degrees; check agrees with 4
    followers, with the delay margin and without string amplification."""
    for rate in (20, 50):
        config = load_config(CONFIG / f"ardupilot_rover_{rate}hz.yaml")
        report = check_config(config, seeds=1, margin=0.2, jobs=1)
        assert report.ok, report.format()
        assert report.delayed and all(run["held"] for run in report.delayed)
        assert report.simulated[0]["amplification"] <= 1.0 + STRING_GROWTH
        matches = [
            level
            for level in FEEDFORWARD_LEVELS
            if design(config, rate, config.funnels[0].rho_inf, 2.0, level).kp
            == pytest.approx(config.kp[0], rel=1e-6)
        ]
        assert matches and matches[0].gain_scale < 1.0


ISSUE_18 = DATA / "sitl" / "ardupilot_rover_20hz_issue18.yaml"


def on_sitl_model(config, reverse: bool):
    """``config``'s controller in the world measured on ArduPilot Rover SITL: the shipped rover
    config's simulation section (rover fitted to SITL recordings, path delay fitted to a SITL
    platoon run, the leader a rover too); ``reverse``: the node without --no-reverse."""
    world = load_config(ROVER).raw["simulation"]
    leader = {"profile": "csv", "path": str(CONFIG / "ardupilot_rover_leader.csv")}
    vehicle = {**world["vehicle"], "reverse": reverse}
    return config.replace("simulation", vehicle=vehicle, leader=leader, duration=45.0)


def test_the_issue_18_config_passed_check_on_its_own_model():
    config = load_config(ISSUE_18).replace(vehicles=2)
    assert check_config(config, seeds=1, margin=0.2, duration=30.0, jobs=1).ok


@pytest.mark.parametrize(
    ("reverse", "followers", "ok"),
    [(True, 1, True), (True, 2, False), (False, 4, False)],
)
def test_check_rejects_what_failed_on_sitl(reverse, followers, ok):
    """Issue 18 on SITL, the shipped config of then: follower 1 held, follower 2 lost its funnel
    (reversing); with 4 followers 3 and 4 lost theirs, also with --no-reverse."""
    config = on_sitl_model(load_config(ISSUE_18).replace(vehicles=followers), reverse)
    report = check_config(config, seeds=1, margin=0.2, jobs=1)
    assert report.ok == ok, report.format()
    if not ok:  # lost on the nominal model already, not only with the delay margin
        assert any("funnel lost" in r and "dead time" not in r for r in report.reasons)


def designed(followers: int, level: int, rho_inf: float):
    # the rover's vehicle with the cooperation these figures were measured with (the shipped
    # config feeds 0.2 s of the leader's acceleration forward since, which damps the string)
    config = load_config(ROVER).replace(vehicles=followers)
    config = config.replace("cooperative", leader_accel_gain=0.5)
    candidate = design(config, 20.0, rho_inf, 2.0, FEEDFORWARD_LEVELS[level])
    config = config.replace("funnel", rho_inf=rho_inf)
    return config.replace("gains", kp=candidate.kp)


def test_the_delay_margin_decides_on_a_delayed_vehicle():
    """One follower, the 60-degree loop, a narrow funnel: held with 23% to spare on the fitted
    delay, lost with one input period (50 ms) more."""
    report = check_config(designed(1, 0, 0.9), seeds=1, margin=0.2, jobs=1)
    assert report.simulated[0]["held"] and report.simulated[0]["margin"] >= 0.2
    assert not report.delayed[0]["held"]
    assert not report.ok and all("50 ms more dead time" in r for r in report.reasons)


def test_string_amplification_decides_on_a_delayed_vehicle():
    """Two followers, the 60-degree loop, held with margin but the errors grow down the string;
    the same funnel with the loop at 1/sqrt 2 of it passes."""
    report = check_config(designed(2, 0, 1.5), seeds=1, margin=0.2, jobs=1)
    assert report.simulated[0]["held"] and report.simulated[0]["margin"] >= 0.2
    assert report.simulated[0]["amplification"] > 1.3
    assert not report.ok and any("string-unstable" in r for r in report.reasons)
    assert check_config(designed(2, 1, 1.5), seeds=1, margin=0.2, jobs=1).ok


def test_the_papers_vehicles_get_no_delay_margin_or_string_rule(robots):
    report = check_config(robots.replace("simulation", duration=3.0), seeds=1, jobs=1)
    assert report.delayed == []
    assert not any("string" in r or "dead time" in r for r in report.reasons)


@pytest.mark.parametrize("name", ["large_pf_100hz.yaml", "large_pf_relay_100hz.yaml"])
def test_tune_designs_the_full_feedforward_dynamic_configs(name):
    """Dynamic mode, the leader's speed fed forward whole: kp from the velocity loop (CASCADE x
    slower at e = 0), which reproduces the hand design's kp and c; tune then passes."""
    config = load_config(CONFIG / name)
    candidate = design(config, 100.0, config.funnels[0].rho_inf, 30000.0, RULE_LEVELS[0])
    assert candidate.feasible and not candidate.warning
    assert candidate.kp == pytest.approx(config.kp[0], rel=1e-6)
    assert candidate.c == pytest.approx(config.velocity_funnel.c, rel=1e-6)
    assert candidate.position_gain == pytest.approx(candidate.velocity_gain / 10.0)
    small = config.replace(vehicles=3).replace("simulation", duration=30.0)
    tuned, runs, rules = tune(small, 100.0, limit=30000.0, seeds=1, refine=1, jobs=1, log=len)
    assert tuned is not None, rules.problem
    assert tuned.cooperation == config.cooperation and runs and all(r["held"] for r in runs)


def test_tune_says_when_infeasible(paper_pf, tmp_path, capsys):
    code = main(
        [
            "tune",
            str(CONFIG / "paper_pf.yaml"),
            "--rate",
            "100",
            "--u-max",
            "5000",
            "--out",
            str(tmp_path / "x.yaml"),
        ]
    )
    assert code == 1 and "infeasible" in capsys.readouterr().out
    assert not (tmp_path / "x.yaml").exists()


def test_seed_runs_on_dask_equal_the_in_process_runs():
    import dataclasses

    from ppc_embedded.sim.check import simulate_seeds
    from ppc_embedded.sim.scenario import simulation_spec

    config = load_config(CONFIG / "ir_robots_50hz.yaml")
    spec = dataclasses.replace(simulation_spec(config), duration=2.0)
    assert simulate_seeds(config, spec, 2, jobs=2) == simulate_seeds(config, spec, 2, jobs=1)


def test_check_writes_the_record_a_node_verifies_and_an_edit_invalidates_it(tmp_path, capsys):
    from ppc_embedded.verdict import record_path, verify_verdict

    path = tmp_path / "robots.yaml"
    text = (CONFIG / "ir_robots_50hz.yaml").read_text().replace("duration: 18.0", "duration: 3.0")
    path.write_text(text)
    assert main(["check", str(path), "--seeds", "1", "--jobs", "1"]) == 0
    assert "verdict record:" in capsys.readouterr().out
    assert record_path(path).exists()
    assert verify_verdict(load_config(path)).ok
    path.write_text(text.replace("input_timeout: 0.2", "input_timeout: 0.3"))
    assert not verify_verdict(load_config(path)).ok
    # a check at another rate is not a verdict on this file: no record is written
    record_path(path).unlink()
    main(["check", str(path), "--seeds", "1", "--jobs", "1", "--rate", "40"])
    assert not record_path(path).exists()
