"""ppc check, ppc tune and ppc compare: estimates, verdicts, the search, the comparison."""

import math

import numpy as np
import pytest

from ppc_embedded.cli import main
from ppc_embedded.law import funnel_term
from ppc_embedded.sim.check import check_config, estimate_loops, required_force
from ppc_embedded.sim.compare import comparison_config, run_case, sigma_min_s
from ppc_embedded.sim.scenario import simulation_spec
from ppc_embedded.sim.tune import RULE_LEVELS, design, tune
from tests.conftest import CONFIG


def test_loop_estimate_paper_pf(paper_pf):
    loops, notes = estimate_loops(paper_pf)
    position, velocity = loops
    assert (position.stage, velocity.stage) == ("position", "velocity")
    # at the steady state of a 25 m/s leader the PF error sits far out in its funnel
    assert 0.5 < position.operating_fraction < 0.95
    assert 1000 < position.required_rate < 5000 and 1000 < velocity.required_rate < 5000
    assert notes == []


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


def test_sigma_min_of_s():
    for n in (1, 2, 10, 150):
        assert sigma_min_s(n) == pytest.approx(2 * math.sin(math.pi / (2 * (2 * n + 1))))


def test_comparison_settings(paper_pf):
    config = comparison_config(paper_pf, 25, "bd", 1000.0, 30.0, 3)
    assert config.vehicles == 25 and config.architecture == "bd"
    assert config.funnels[0].rho_inf == pytest.approx(0.5 * sigma_min_s(25) / 5.0)
    assert config.funnels[0].decay == 2.0 and config.velocity_funnel.decay == 2.0
    assert (config.kp[0], config.kv[0]) == (10.0, 1000.0)


def test_compare_runs_ppc_and_linear(tmp_path, capsys):
    code = main(
        [
            "compare",
            str(CONFIG / "paper_pf.yaml"),
            "--vehicles",
            "3",
            "--rate",
            "500",
            "--duration",
            "6",
            "--t-s",
            "3",
            "--jobs",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "ppc-pf" in out and "linear-bd" in out
    rows = np.genfromtxt(
        tmp_path / "compare.csv", delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert len(rows) == 4 and np.isfinite(rows["E_ts"]).all() and (rows["E_ss"] > 0).all()
    assert (tmp_path / "compare.png").stat().st_size > 10_000


def test_linear_baseline_case_differs_from_ppc():
    ppc = run_case((str(CONFIG / "paper_pf.yaml"), "ppc", "pf", 3, 500.0, 6.0, 3.0, 1, None))
    linear = run_case(
        (str(CONFIG / "paper_pf.yaml"), "linear", "pf", 3, 500.0, 6.0, 3.0, 1, (4.0, 8.0))
    )
    assert ppc["E_ts"] != linear["E_ts"] and (linear["kp"], linear["kv"]) == (4.0, 8.0)
    assert (ppc["kp"], ppc["kv"]) == (0.1, 100.0)
