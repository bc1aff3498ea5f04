"""String-stability metrics (sim.metrics): peak errors, amplification, the verdict."""

import math

import numpy as np
import pytest

from ppc_embedded import load_config
from ppc_embedded.sim.engine import simulate
from ppc_embedded.sim.metrics import STRING_TOLERANCE, Tracker, string_amplification
from tests.conftest import CONFIG

DT = 0.01


def _feed(config, amplitudes, t_s=5.0, duration=20.0, chunks=1, speeds=0.0, headway=0.0):
    """A Tracker fed spacing errors e_i(t) = amplitudes[i] sin(t) (x 100 before t_s)."""
    n = config.vehicles
    t = np.arange(0.0, duration, DT)
    e = np.sin(t)[:, None] * np.asarray(amplitudes)[None, :]
    e[t < t_s] *= 100.0  # the transient must not count
    v = np.full((len(t), n + 1), speeds)
    desired = np.array([f.desired_gap for f in config.funnels]) + headway * v[:, 1:]
    gaps = desired + e
    p = np.column_stack([np.zeros(len(t)), -np.cumsum(gaps, axis=1)])
    tracker = Tracker(config, t_s, duration, headway=headway)
    zeros = np.zeros((len(t), n))
    for part in np.array_split(np.arange(len(t)), chunks):
        tracker.update(t[part], DT, p[part], v[part], zeros[part], zeros[part].astype(np.int64))
    return tracker.metrics()


def test_growing_errors_are_string_unstable(paper_pf):
    config = paper_pf.replace(vehicles=4)
    m = _feed(config, [0.01, 0.02, 0.04, 0.08])
    np.testing.assert_allclose(m.peak_error, [0.01, 0.02, 0.04, 0.08], rtol=1e-4)
    assert m.amplification_inf == pytest.approx(8.0, rel=1e-4)
    assert m.amplification_l2 == pytest.approx(8.0, rel=1e-3)
    assert not m.string_stable
    assert m.as_dict()["amplification_inf"] == m.amplification_inf
    assert m.peak_output is m.max_abs_output


def test_decaying_errors_are_string_stable(paper_pf):
    config = paper_pf.replace(vehicles=4)
    m = _feed(config, [0.08, 0.04, 0.02, 0.01])
    assert m.amplification_inf == pytest.approx(1.0) and m.amplification_l2 == pytest.approx(1.0)
    assert m.string_stable and m.as_dict()["string_stable"] is True


def test_tolerance_is_the_verdicts_edge(paper_pf):
    config = paper_pf.replace(vehicles=2)
    assert _feed(config, [1.0, 1.0 + 0.9 * STRING_TOLERANCE]).string_stable
    assert not _feed(config, [1.0, 1.0 + 1.1 * STRING_TOLERANCE]).string_stable


def test_chunks_give_the_same_metrics(paper_pf):
    config = paper_pf.replace(vehicles=3)
    one, many = _feed(config, [0.1, 0.3, 0.2]), _feed(config, [0.1, 0.3, 0.2], chunks=7)
    np.testing.assert_allclose(one.peak_error, many.peak_error)
    assert one.amplification_l2 == pytest.approx(many.amplification_l2, rel=1e-12)


def test_time_headway_errors_are_against_the_policy(paper_pf):
    config = paper_pf.replace(vehicles=3)
    with_policy = _feed(config, [0.1, 0.2, 0.1], speeds=20.0, headway=0.5)
    np.testing.assert_allclose(with_policy.peak_error, [0.1, 0.2, 0.1], rtol=1e-4)
    constant = Tracker(config, 5.0, 20.0)  # the same run, judged with constant spacing
    t = np.arange(0.0, 20.0, DT)
    gaps = 4.0 + 0.5 * 20.0 + np.sin(t)[:, None] * [0.1, 0.2, 0.1]
    p = np.column_stack([np.zeros(len(t)), -np.cumsum(gaps, axis=1)])
    zeros = np.zeros((len(t), 3))
    constant.update(t, DT, p, np.full((len(t), 4), 20.0), zeros, zeros.astype(np.int64))
    assert constant.metrics().peak_error.min() > 9.0


def test_no_tick_after_t_s_gives_no_verdict(paper_pf):
    m = _feed(paper_pf.replace(vehicles=2), [0.1, 0.1], t_s=30.0)
    assert np.isnan(m.peak_error).all() and math.isnan(m.amplification_inf)
    assert not m.string_stable


def test_amplification_edge_cases():
    assert string_amplification(np.array([0.0, 0.0])) == 1.0
    assert string_amplification(np.array([0.0, 1e-3])) == math.inf
    assert string_amplification(np.array([2.0, 1.0, 3.0])) == 1.5


def test_verdict_on_known_unstable_and_stable_platoons():
    """config/paper_pf_100hz.yaml: N = 10 holds (every follower the same steady error), N = 30
    is the string instability of issue 9 (the tail's errors and forces grow to the limit)."""
    base = load_config(CONFIG / "paper_pf_100hz.yaml")
    verdicts = {}
    for n in (10, 30):
        config = base.replace(vehicles=n).replace("simulation", initial={}, duration=30.0)
        verdicts[n] = simulate(config, record_hz=10.0).metrics
    stable, unstable = verdicts[10], verdicts[30]
    assert stable.string_stable and stable.amplification_inf < 1.0 + STRING_TOLERANCE
    assert not unstable.string_stable and unstable.amplification_inf > 5.0
    assert unstable.amplification_l2 > 2.0
    assert unstable.peak_error[-1] > 10 * unstable.peak_error[0]
    assert unstable.max_abs_output[-1] > 2 * unstable.max_abs_output[0]
