"""ppc compare and the baseline laws (sim.baseline): linear PF/BD, Plexe's ACC, CACC, Ploeg."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppc_embedded import load_config
from ppc_embedded.cli import build_parser, main
from ppc_embedded.config import ConfigError
from ppc_embedded.controller import Status
from ppc_embedded.sim.baseline import (
    ACC,
    CACC,
    LAWS,
    LINEAR_GAINS,
    PLEXE_GAINS,
    LinearBaseline,
    LongitudinalLaw,
    PloegCACC,
    gain_set,
    parse_gain_set,
)
from ppc_embedded.sim.compare import (
    Case,
    _metrics_with_headway,
    case_config,
    cases_of,
    comparison_config,
    run_case,
    sigma_min_s,
)
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.models import build_plant
from tests.conftest import CONFIG

PF_100HZ = str(CONFIG / "paper_pf_100hz.yaml")


@pytest.fixture
def small():
    """N = 3, V2V every tick (these tests count ticks; the road channel:
    tests/test_v2v_channel.py)."""
    config = load_config(PF_100HZ).replace(vehicles=3)
    return config.replace("simulation", initial={}, duration=12.0, v2v={"rate_hz": None})


def _state(law, gaps, speeds):
    """Put the plant in a state: leader at 0, the given gaps and speeds (N+1)."""
    law.plant.p[:] = np.concatenate([[0.0], -np.cumsum(gaps)])
    law.plant.v[:] = speeds


def test_sigma_min_of_s():
    for n in (1, 2, 10, 150):
        assert sigma_min_s(n) == pytest.approx(2 * math.sin(math.pi / (2 * (2 * n + 1))))


def test_comparison_settings(paper_pf):
    config = comparison_config(paper_pf, 25, "bd", 1000.0, 30.0, 3)
    assert config.vehicles == 25 and config.architecture == "bd"
    assert config.funnels[0].rho_inf == pytest.approx(0.5 * sigma_min_s(25) / 5.0)
    assert config.funnels[0].decay == 2.0 and config.velocity_funnel.decay == 2.0
    assert (config.kp[0], config.kv[0]) == (10.0, 1000.0)


def test_every_law_is_a_feedback_linearised_longitudinal_law(small):
    plant, _ = build_plant(small)
    laws = [LinearBaseline(small, plant, 4.0, 8.0)] + [cls(small, plant) for cls in LAWS.values()]
    assert all(isinstance(law, LongitudinalLaw) for law in laws)

    class Constant(LongitudinalLaw):
        def acceleration(self, gaps, v, a):
            return np.full(len(gaps), 0.5)

    law = Constant(small, plant, model_error=0.0)
    speeds = np.array([10.0, 9.0, 11.0, 10.0])
    _state(law, np.full(3, 4.0), speeds)
    force = law.step(0.0, np.full(3, 4.0), None, speeds[1:])
    # the exact model: drag compensated, m a commanded (the disturbance is not known)
    np.testing.assert_allclose(force + plant.followers.drag(speeds[1:]), plant.followers.mass * 0.5)
    wrong = Constant(small, plant, model_error=0.15, seed=4)
    assert not np.allclose(wrong.step(0.01, np.full(3, 4.0), None, speeds[1:]), force)


def test_saturation_is_clipped_and_flagged(small):
    config = small.replace("limits", output=100.0)
    plant, _ = build_plant(config)
    law = LinearBaseline(config, plant, 64.0, 64.0)
    force = law.step(0.0, np.array([5.0, 4.0, 4.0]), None, plant.v[1:])
    assert force[0] == 100.0 and law.flags[0] == int(Status.SATURATED) and law.flags[1] == 0


def test_acc_is_rajamanis_time_headway_law(small):
    plant, _ = build_plant(small)
    law = ACC(small, plant, headway=1.2, lam=0.1)
    gaps, v = np.array([20.0, 15.0, 30.0]), np.array([20.0, 18.0, 21.0, 19.0])
    expected = -(v[1:] - v[:-1] + 0.1 * (4.0 + 1.2 * v[1:] - gaps)) / 1.2
    np.testing.assert_allclose(law.acceleration(gaps, v, np.zeros(4)), expected)


def test_cacc_has_plexes_coefficients_and_uses_v2v(small):
    plant, _ = build_plant(small)
    law = CACC(small, plant)
    np.testing.assert_allclose(law.alpha, (0.5, 0.5, -0.3, -0.1, -0.04))
    law.inbox.leader_speed[:] = 20.0
    law.inbox.leader_accel[:] = 1.0
    law.inbox.predecessor_accel[:] = [1.0, 2.0, 3.0]
    gaps, v = np.array([5.0, 4.0, 3.0]), np.array([20.0, 19.0, 21.0, 20.0])
    expected = (
        0.5 * np.array([1.0, 2.0, 3.0])
        + 0.5 * 1.0
        - 0.3 * (v[1:] - v[:-1])
        - 0.1 * (v[1:] - 20.0)
        - 0.04 * (4.0 - gaps)
    )
    np.testing.assert_allclose(law.acceleration(gaps, v, np.zeros(4)), expected)


@pytest.mark.parametrize(("delay", "ticks"), [(None, 1), (0.0, 1), (0.05, 5)])
def test_v2v_arrives_late_by_the_delay(small, delay, ticks):
    plant, _ = build_plant(small)
    law = CACC(small, plant, v2v_delay=delay)
    for k in range(12):
        plant.v[0] = float(k)  # the leader's speed tells the tick it was sent
        law.step(k / small.rate_hz, plant.gaps, None, plant.v[1:])
    np.testing.assert_array_equal(law.inbox.leader_speed, 11.0 - ticks)
    assert law.inbox.leader_accel[0] == pytest.approx(small.rate_hz)  # +1 m/s per tick
    with pytest.raises(ValueError, match="v2v_delay"):
        CACC(small, plant, v2v_delay=-1.0)


def test_ploeg_integrates_with_the_predecessors_desired_acceleration(small):
    plant, _ = build_plant(small)
    law = PloegCACC(small, plant, headway=0.5, kp=0.2, kd=0.7)
    gaps, v = np.array([6.0, 5.0, 7.0]), np.array([2.0, 1.0, 3.0, 2.0])
    _state(law, gaps, v)
    law._last_speeds[:] = v  # no measured acceleration
    dt = 1.0 / small.rate_hz
    law.step(0.0, gaps, None, v[1:])
    first = law.u.copy()  # the desired accelerations (step returns the forces)
    received = np.zeros(3)  # nothing sent before tick 0
    drive = 0.2 * (gaps - 4.0 - 0.5 * v[1:]) + 0.7 * (v[:-1] - v[1:])
    np.testing.assert_allclose(first, dt / 0.5 * (drive + received))
    law.step(dt, gaps, None, v[1:])
    second = law.u
    received = np.array([0.0, first[0], first[1]])  # leader's acceleration, then u_{i-1}
    np.testing.assert_allclose(second, first + dt / 0.5 * (-first + drive + received))


def test_time_headway_laws_are_judged_against_their_policy(small):
    config = small.replace("limits", output=30000.0)
    result = simulate(config, controllers=lambda c, p: ACC(c, p, seed=1), record_hz=config.rate_hz)
    policy = _metrics_with_headway(result, ACC.headway, 10.0)
    assert policy.peak_error.max() < 0.2 * result.metrics.peak_error.min()
    assert policy.e_ss < 0.1 * result.metrics.e_ss


def test_compare_runs_every_law_and_given_ppc_configs(tmp_path, capsys):
    args = ["compare", PF_100HZ, "--vehicles", "3", "--rate", "100", "--duration", "12"]
    args += ["--u-max", "20000", "--jobs", "1", "--out", str(tmp_path), "--ppc", PF_100HZ]
    assert main(args) == 0
    out = capsys.readouterr().out
    for label in ("ppc-pf", "linear-bd", "acc-pf", "cacc-pf", "ploeg-pf", "paper_pf_100hz"):
        assert label in out, label
    rows = np.genfromtxt(
        tmp_path / "compare.csv", delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    assert len(rows) == 8  # ppc and linear on PF and BD, three Plexe laws, one given config
    assert (rows["max_abs_u"] <= 20000.0).all() and (rows["amplification_inf"] >= 1.0).all()
    assert {"collision", "string_stable", "amplification_l2"} <= set(rows.dtype.names)
    given = rows[rows["method"] == f"ppc:{PF_100HZ}"][0]
    assert given["kp"] == pytest.approx(load_config(PF_100HZ).kp[0])  # its own gains
    assert (tmp_path / "compare.png").stat().st_size > 10_000


def test_linear_baseline_case_differs_from_ppc():
    source = str(CONFIG / "paper_pf.yaml")
    ppc = run_case((source, "ppc", "pf", 3, 500.0, 6.0, 3.0, 1, None))
    linear = run_case(Case(source, "linear", "pf", 3, 500.0, 6.0, 3.0, 1, (4.0, 8.0)))
    assert ppc["E_ts"] != linear["E_ts"] and (linear["kp"], linear["kv"]) == (4.0, 8.0)
    assert (ppc["kp"], ppc["kv"]) == (0.1, 100.0)


def test_plexe_cacc_needs_an_accurate_acceleration_loop():
    """Plexe's soft CACC gains (omega_n = 0.2 rad/s) hold the Section V-A string with an exact
    vehicle model and collide with the 15 % model error the baselines use by default."""
    rows = {
        error: run_case(Case(PF_100HZ, "cacc", "pf", 10, 100.0, 60.0, 10.0, 1, model_error=error))
        for error in (0.0, 0.15)
    }
    assert not rows[0.0]["collision"] and rows[0.0]["min_gap"] > 3.0
    assert rows[0.15]["collision"]


def test_v2v_delay_reaches_cooperative_ppc_configs():
    large = CONFIG / "large_pf_100hz.yaml"
    if not large.exists():
        pytest.skip("config/large_pf_100hz.yaml (the core helper's) is not there")
    rows = [
        run_case(Case(PF_100HZ, f"ppc:{large}", "pf", 3, 100.0, 12.0, 10.0, 1, v2v_delay=delay))
        for delay in (None, 0.3)
    ]
    assert rows[0]["E_ss"] != rows[1]["E_ss"]


def test_the_road_channel_reaches_every_law_alike():
    """``--v2v-rate 10 --v2v-loss 0.2 --v2v-burst 3``: the cooperative PPC config and CACC run
    under the same channel (the row says which), and it is not the every-tick one."""
    large = str(CONFIG / "large_pf_100hz.yaml")
    args = _compare_args("--v2v-rate", "10", "--v2v-delay", "0.2", "--v2v-loss", "0.2")
    args.v2v_burst, args.methods, args.ppc = 3.0, ["cacc"], [large]
    cases = [c._replace(duration=8.0, rate=100.0) for c in cases_of(args)]
    assert {c.v2v for c in cases} == {(("rate_hz", 10.0), ("loss", 0.2), ("burst", 3.0))}
    rows = [run_case(c) for c in cases]
    assert {r["v2v"] for r in rows} == {"10 Hz; 200 ms; 20% loss (bursts of 3)"}
    ideal = run_case(cases[0]._replace(v2v=(("rate_hz", None),), v2v_delay=None))
    assert ideal["v2v"] == "every tick; 0 ms" and ideal["E_ts"] != rows[0]["E_ts"]
    with pytest.raises(ConfigError, match=r"simulation\.v2v\.burst"):
        bad = _compare_args("--v2v-loss", "0.5", "--v2v-burst", "0.5")
        cases_of(bad)
    stop = _compare_args("--leader", "emergency_stop", "--ppc", large)
    for case in cases_of(stop):  # every law, the given configs too, behind the same leader
        assert case_config(case).raw["simulation"]["leader"] == {"profile": "emergency_stop"}


def _compare_args(*extra: str):
    argv = ["compare", PF_100HZ, "--vehicles", "3", *extra]
    return build_parser(argv).parse_args(argv)


def test_plexe_gains_are_the_default_and_the_laws_defaults(small):
    plant, _ = build_plant(small)
    assert PLEXE_GAINS["acc"] == {"headway": ACC(small, plant).headway, "lam": 0.1}
    assert PLEXE_GAINS["ploeg"] == {"headway": 0.5, "kp": 0.2, "kd": 0.7}
    assert PLEXE_GAINS["linear-bd"] == dict(zip(("kp", "kv"), LINEAR_GAINS["bd"], strict=True))
    assert gain_set("plexe") == PLEXE_GAINS
    cases = {(c.method, c.architecture): dict(c.law_gains) for c in cases_of(_compare_args())}
    assert _compare_args().baseline_gains == "plexe"
    assert cases[("cacc", "pf")] == {"c1": 0.5, "xi": 1.0, "omega_n": 0.2}
    assert cases[("linear", "pf")] == {"kp": 64.0, "kv": 64.0}
    assert cases[("ppc", "bd")] == {}
    # a case without gains (as before the option) runs with Plexe's
    row = run_case(Case(PF_100HZ, "ploeg", "pf", 2, 100.0, 2.0, 1.0, 1))
    assert row["gains"] == "headway=0.5 kp=0.2 kd=0.7"


def test_the_tuned_gain_set_is_shipped_valid_and_differs_from_plexe():
    tuned = gain_set("tuned")
    assert set(tuned) == set(PLEXE_GAINS)
    for law in ("acc", "cacc", "ploeg"):
        assert tuned[law] != PLEXE_GAINS[law], law
    cases = cases_of(_compare_args("--baseline-gains", "tuned", "--methods", "cacc"))
    assert [dict(c.law_gains) for c in cases] == [tuned["cacc"]]


def test_a_gain_file_reaches_the_laws_and_keeps_plexe_for_the_rest(tmp_path, small):
    path = tmp_path / "gains.yaml"
    path.write_text("cacc: {omega_n: 3.0}\nlinear-pf: {kp: 16, kv: 8}\n", encoding="utf-8")
    cases = cases_of(_compare_args("--baseline-gains", str(path), "--methods", "cacc", "linear"))
    gains = {(c.method, c.architecture): dict(c.law_gains) for c in cases}
    assert gains[("cacc", "pf")] == {"c1": 0.5, "xi": 1.0, "omega_n": 3.0}
    assert gains[("linear", "pf")] == {"kp": 16.0, "kv": 8.0}
    assert gains[("linear", "bd")] == PLEXE_GAINS["linear-bd"]
    plant, _ = build_plant(small)
    law = CACC(small, plant, **gains[("cacc", "pf")])
    assert law.alpha[-1] == pytest.approx(-9.0)  # -omega_n^2
    row = run_case(cases[0]._replace(duration=2.0, t_s=1.0, n=2))
    assert row["gains"] == "c1=0.5 xi=1 omega_n=3"
    linear = next(c for c in cases if c.method == "linear" and c.architecture == "pf")
    row = run_case(linear._replace(duration=2.0, t_s=1.0, n=2))
    assert (row["kp"], row["kv"]) == (16.0, 8.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("pid: {kp: 1}", "pid: unknown law"),
        ("acc: {kp: 1}", "acc.kp: unknown gain"),
        ("acc: {lam: .nan}", "acc.lam: must be finite and > 0"),
        ("cacc: {omega_n: .inf}", "cacc.omega_n: must be finite and > 0"),
        ("ploeg: {kd: 0}", "ploeg.kd: must be finite and > 0"),
        ("linear-bd: {kv: -4}", "linear-bd.kv: must be finite and > 0"),
        ("ploeg: {headway: fast}", "ploeg.headway: expected a number"),
        ("acc: {lam: true}", "acc.lam: expected a number"),
        ("cacc: {xi: 0.5}", "cacc.xi: must be >= 1"),
        ("cacc: {c1: 1.5}", "cacc.c1: must be <= 1"),
        ("acc: 4", "acc: expected a mapping"),
        ("[acc]", "expected a mapping law"),
        ("acc: {lam: [", "not valid YAML"),
    ],
)
def test_a_bad_gain_file_is_one_clear_error_naming_the_key(tmp_path, capsys, text, message):
    path = tmp_path / "gains.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as error:
        gain_set(str(path))
    assert str(error.value).startswith(f"{path}: ") and message in str(error.value)
    argv = ["compare", PF_100HZ, "--vehicles", "3", "--baseline-gains", str(path)]
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err and "Traceback" not in err


def test_a_missing_gain_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        gain_set(str(tmp_path / "nope.yaml"))
    assert parse_gain_set({}) == PLEXE_GAINS


def test_tuned_cacc_holds_where_plexes_default_collides():
    """The 15 % model error leaves an acceleration bias; the tuned gap loop rejects it (the
    Plexe-default run of the same case collides: test_plexe_cacc_needs_an_accurate_...)."""
    tuned = tuple(gain_set("tuned")["cacc"].items())
    row = run_case(Case(PF_100HZ, "cacc", "pf", 10, 100.0, 60.0, 10.0, 1, law_gains=tuned))
    assert not row["collision"] and row["min_gap"] > 3.5 and row["max_gap"] < 4.5


@given(
    law=st.sampled_from(sorted(PLEXE_GAINS)),
    data=st.data(),
    value=st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10, 10),
)
@settings(max_examples=200, deadline=None)
def test_any_gain_is_taken_or_refused_by_name(law, data, value):
    key = data.draw(st.sampled_from(sorted(PLEXE_GAINS[law])))
    above = value >= 1.0 if (law, key) == ("cacc", "xi") else value > 0.0
    below = value <= 1.0 if (law, key) == ("cacc", "c1") else True
    if math.isfinite(value) and above and below:
        gains = parse_gain_set({law: {key: value}}, "g.yaml")
        assert gains[law][key] == float(value)
        assert {k: v for k, v in gains.items() if k != law} == {
            k: v for k, v in PLEXE_GAINS.items() if k != law
        }
    else:
        with pytest.raises(ConfigError, match=rf"^g\.yaml: {law}\.{key}: "):
            parse_gain_set({law: {key: value}}, "g.yaml")
