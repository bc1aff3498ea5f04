"""The sampled-data (zero-order-hold) funnel law study and its sampling bound."""

import math

import numpy as np
import pytest

from ppc_embedded import load_config
from ppc_embedded.cli import build_parser, main
from ppc_embedded.config import ConfigError
from ppc_embedded.sim.baseline import LAWS, PLEXE_GAINS, parse_gain_set
from ppc_embedded.sim.compare import Case, cases_of, law_class, run_case
from ppc_embedded.sim.models import build_plant
from studies.sampled_funnel.law import (
    DEFAULT_GAINS,
    METHOD,
    SampledFunnel,
    plant_sampling_bound,
    sampling_bound,
)
from tests.conftest import CONFIG

PF_100HZ = str(CONFIG / "paper_pf_100hz.yaml")
GAINS = {"beta": 8.0, "lam": 0.1, "horizon": 1.0, "rho_inf": 0.1, "decay": 2.0}
# Section V-A with |u| <= 30 kN and 15 % model error (follower 1's funnel: m = 3.8 m each side)
PLANT = {
    "mass": (500.0, 1500.0),
    "drag_linear": 50.0,
    "drag_quadratic": 25.0,
    "disturbance": 1500.0,
    "leader_accel": 1.5,
    "top_speed": 25.0,
    "u_max": 30000.0,
    "model_error": 0.15,
    "m_lower": 3.8,
    "m_upper": 3.8,
}


@pytest.fixture
def three():
    config = load_config(PF_100HZ).replace(vehicles=3)
    return config.replace("simulation", initial={}, duration=5.0)


def test_the_study_is_not_in_the_product_but_compare_imports_it(three):
    assert "sampled" not in LAWS and "sampled" not in PLEXE_GAINS
    assert law_class(METHOD) is SampledFunnel and DEFAULT_GAINS == GAINS
    plant, _ = build_plant(three)
    law = SampledFunnel(three, plant)
    assert not law.cooperative and law.headway == 0.0
    assert (law.beta, law.lam, law.horizon, law.decay) == (8.0, 0.1, 1.0, 2.0)
    assert SampledFunnel.prescribed_funnel(GAINS) == {"rho_inf": 0.1, "decay": 2.0}


def test_two_samples_by_hand(three):
    """psi(0) = 3.8 m; psi(0.01) = 3.8 ((1 - 1/38) exp(-0.02) + 1/38) = 3.72673509 m."""
    plant, _ = build_plant(three)
    law = SampledFunnel(three, plant, **GAINS)
    v, a = plant.v.copy(), np.zeros(4)
    # first sample: no previous one, the prediction is e itself; |w| = 0, 0.132, 0.026
    first = law.acceleration(np.array([4.0, 4.5, 3.9]), v, a)
    np.testing.assert_allclose(first, [0.0, 8.0 * 0.5 / 3.8, 0.0])
    # e = 0.01, 0.5, -0.12; predictions e + 1 s (e - e_prev) / 0.01 s = 1.01, 0.5, -2.12
    second = law.acceleration(np.array([4.01, 4.5, 3.88]), v, a)
    np.testing.assert_allclose(second, [2.16811762, 1.07332555, -4.55090034], rtol=1e-8)


def test_inside_the_activation_threshold_the_input_is_zero(three):
    plant, _ = build_plant(three)
    law = SampledFunnel(three, plant, **GAINS)
    gaps = np.array([4.3, 3.7, 4.0])  # |w| = 0.079 < lam, and it stays (no change)
    for _ in range(3):
        np.testing.assert_array_equal(law.acceleration(gaps, plant.v, np.zeros(4)), 0.0)


def test_a_lost_sample_holds_the_last_command_and_the_next_one_resumes(three):
    plant, _ = build_plant(three)
    law = SampledFunnel(three, plant, **GAINS)
    v, a = plant.v.copy(), np.zeros(4)
    held = law.acceleration(np.array([4.0, 4.5, 3.9]), v, a)
    lost = law.acceleration(np.array([math.nan, 4.5, math.inf]), v, a)
    assert lost[0] == held[0] and lost[2] == held[2] and np.isfinite(lost).all()
    # e_{k-1} kept from the last valid sample: the predictions of test_two_samples_by_hand,
    # 1.01 and -2.12 m, now at the third sample's psi
    resumed = law.acceleration(np.array([4.01, 4.5, 3.88]), v, a)
    psi = 3.8 * ((1 - 1 / 38) * math.exp(-2.0 * 0.02) + 1 / 38)
    np.testing.assert_allclose(resumed[[0, 2]], [8.0 * 1.01 / psi, -8.0 * 2.12 / psi], rtol=1e-8)


@pytest.mark.parametrize(
    ("gains", "message"),
    [
        ({"lam": 1.0}, "sampled.lam"),
        ({"lam": 2.5}, "sampled.lam"),
        ({"rho_inf": 3.8}, "sampled.rho_inf"),
    ],
)
def test_gains_outside_the_design_are_refused(three, gains, message):
    plant, _ = build_plant(three)
    with pytest.raises(ValueError, match=message):
        SampledFunnel(three, plant, **{**GAINS, **gains})


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"sampled": {"beta": -1}}, "g.yaml: sampled.beta: must be finite and > 0"),
        ({"sampled": {"horizon": math.nan}}, "g.yaml: sampled.horizon: must be finite"),
        ({"sampled": {"gain": 1}}, "g.yaml: sampled.gain: unknown gain"),
        ({"sampled": {"lam": "low"}}, "g.yaml: sampled.lam: expected a number"),
    ],
)
def test_a_bad_gain_set_names_the_key(data, message):
    with pytest.raises(ConfigError, match=f"^{message}"):
        parse_gain_set(data, "g.yaml", {**PLEXE_GAINS, "sampled": DEFAULT_GAINS})


def test_the_sampling_bound_by_hand():
    # drag(25) = (50 + 25 * 25) 25 = 16875 N; R = (0.15 * 16875 + 1500) / 500 = 8.0625 m/s^2
    first = sampling_bound(**PLANT, **GAINS)
    assert first.drift == pytest.approx(1.5 + 8.0625)
    # B = 9.5625 + 1.15 * 8 / 2 = 14.1625; tau = sqrt(0.9 * 0.1 / B)
    assert first.tau == pytest.approx(math.sqrt(0.09 / 14.1625)) == pytest.approx(0.0797171)
    assert first.rate_hz == pytest.approx(12.5443, rel=1e-4)
    assert first.beta_needed == pytest.approx(9.5625 / 0.85)  # 11.25 m/s^2
    assert first.beta_allowed == pytest.approx((30000 - 1.15 * 16875) / (1.15 * 1500))
    assert not first.authority  # 11.25 > 6.14: the input bound cannot dominate the drift
    # follower 2: its predecessor may accelerate by 1.15 beta + R; no beta dominates that
    second = sampling_bound(**PLANT, **GAINS, follower=2)
    assert second.drift == pytest.approx(1.15 * 8 + 2 * 8.0625)
    assert second.tau == pytest.approx(math.sqrt(0.09 / (25.325 + 4.6)))
    assert second.beta_needed == math.inf and not second.authority
    # an exact, disturbance-free model of follower 1: both conditions hold
    calm = sampling_bound(**{**PLANT, "disturbance": 0.0, "model_error": 0.0}, **GAINS)
    assert calm.beta_needed == pytest.approx(1.5) and calm.beta_allowed == pytest.approx(8.75)
    assert calm.authority
    # a fast funnel: tau <= (1 - lam) / decay = 0.9 / 20 binds
    assert sampling_bound(**PLANT, **{**GAINS, "decay": 20.0}).tau == pytest.approx(0.045)


def test_the_plant_bound_reads_the_config():
    config = load_config(PF_100HZ).replace("limits", output=30000.0)
    from_config = plant_sampling_bound(config, GAINS)
    by_hand = sampling_bound(**PLANT, **GAINS)
    assert from_config.tau == pytest.approx(by_hand.tau, rel=1e-6)
    assert from_config.beta_allowed == pytest.approx(by_hand.beta_allowed)


@pytest.mark.parametrize(
    "change",
    [
        {"disturbance": math.nan},
        {"u_max": math.inf},
        {"beta": -1.0},
        {"lam": 0.0},
        {"lam": 1.0},
        {"mass": (1500.0, 500.0)},
        {"rho_inf": 0.0},
        {"follower": 0},
    ],
)
def test_the_bound_refuses_bad_numbers(change):
    with pytest.raises(ValueError, match="sampling_bound"):
        sampling_bound(**{**PLANT, **GAINS, **change})


def _case(**gains) -> Case:
    law_gains = tuple({**GAINS, **gains}.items())
    return Case(
        PF_100HZ, METHOD, "pf", 10, 100.0, 30.0, 10.0, 1, None, 30000.0, None, 0.15, law_gains
    )


def test_ten_followers_hold_the_funnel_and_break_without_the_prediction():
    held = run_case(_case())
    assert held["funnels_held"] and not held["collision"] and held["rho_inf"] == 0.1
    assert held["max_abs_u"] <= 30000.0 and held["max_steady_error"] < 0.1
    # no derivative-free prediction (horizon one sample): the relay-like loop collides
    broken = run_case(_case(horizon=0.01))
    assert broken["collision"] and not broken["funnels_held"]


def test_compare_runs_the_law_with_its_funnel_verdict(tmp_path, capsys):
    argv = ["compare", PF_100HZ, "--vehicles", "3", "--methods", METHOD, "--rate", "100"]
    argv += ["--duration", "5", "--t-s", "2", "--jobs", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "sampled-pf" in table and "funnels held" in table


def test_a_gain_set_row_reaches_the_imported_law(tmp_path):
    """``--baseline-gains FILE`` with a ``sampled:`` row: compare's rows include the study's."""
    path = tmp_path / "gains.yaml"
    path.write_text("sampled: {rho_inf: 0.2}\n")
    argv = ["compare", PF_100HZ, "--vehicles", "3", "--methods", METHOD]
    argv += ["--baseline-gains", str(path)]
    (case,) = cases_of(build_parser(argv).parse_args(argv))
    assert dict(case.law_gains)["rho_inf"] == 0.2 and dict(case.law_gains)["beta"] == 8.0


def test_compare_refuses_what_it_cannot_import(capsys):
    with pytest.raises(SystemExit):
        main(["compare", PF_100HZ, "--methods", "studies.nothing:Law"])
    assert "cannot import Law from studies.nothing" in capsys.readouterr().err
