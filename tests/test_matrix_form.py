"""Per-vehicle outputs equal the paper's matrix forms on random feasible states (N up to 50)."""

import numpy as np
import pytest

from ppc_embedded import parse_config
from ppc_embedded.controller import VehicleController


def matrix_v_d(config, gaps, t, architecture):
    """kp [S^T] rho^-1 r_p eps_p (eqs. v_d_predecessor_f, v_d_bidirectional), with numpy."""
    n = config.vehicles
    f = config.funnels
    desired = np.array([x.desired_gap for x in f])
    m_lo = np.array([x.m_lower for x in f])
    m_up = np.array([x.m_upper for x in f])
    floor = np.array([x.rho_inf for x in f]) / np.maximum(m_lo, m_up)
    decay = np.array([x.decay for x in f])
    rho = np.diag((1 - floor) * np.exp(-decay * t) + floor)
    xi = np.linalg.solve(rho, gaps - desired)
    r_p = np.diag((1 / m_lo + 1 / m_up) / ((1 + xi / m_lo) * (1 - xi / m_up)))
    eps_p = np.log((1 + xi / m_lo) / (1 - xi / m_up))
    s = np.eye(n) - np.eye(n, k=-1)  # s_ii = 1, s_{i+1,i} = -1
    kp = np.diag(config.kp)
    g = np.linalg.inv(rho) @ r_p @ eps_p
    return kp @ (s.T @ g if architecture == "bd" else g)


def random_config(rng, n, architecture):
    overrides = {
        i: {
            "desired_gap": float(rng.uniform(3.0, 5.0)),
            "kp": float(rng.uniform(0.05, 2.0)),
            "rho_inf": float(rng.uniform(0.01, 0.5)),
            "decay": float(rng.uniform(0.05, 2.0)),
        }
        for i in range(1, n + 1)
    }
    return parse_config(
        {
            "platoon": {
                "vehicles": n,
                "architecture": architecture,
                "mode": "kinematic",
                "rate_hz": 100,
                "desired_gap": 4.0,
                "collision_gap": 0.5,
                "connectivity_gap": 8.0,
            },
            "funnel": {"rho_inf": 0.1, "decay": 0.1},
            "gains": {"kp": 1.0},
            "vehicles": overrides,
        }
    )


@pytest.mark.parametrize("architecture", ["pf", "bd"])
@pytest.mark.parametrize("n", [1, 2, 7, 50])
def test_per_vehicle_equals_matrix_form(architecture, n):
    rng = np.random.default_rng(n * 7 + len(architecture))
    for _ in range(5):
        config = random_config(rng, n, architecture)
        t = float(rng.uniform(0.0, 20.0))
        # a feasible state: each error strictly inside its funnel at time t (90% of the width)
        gaps = []
        for funnel in config.funnels:
            rho = funnel.rho(t)
            u = rng.uniform(-0.9, 0.9)
            e = u * (funnel.m_upper if u > 0 else funnel.m_lower) * rho
            gaps.append(funnel.desired_gap + e)
        gaps = np.array(gaps)
        expected = matrix_v_d(config, gaps, t, architecture)
        got = []
        for i in range(1, n + 1):
            ctrl: VehicleController = config.controller(i)
            rear = gaps[i] if i < n else None
            ctrl.step(0.0, float(gaps[i - 1]), rear, None)  # engage at t = 0
            got.append(ctrl.step(t, float(gaps[i - 1]), rear, None))
            assert ctrl.flags == 0
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)
