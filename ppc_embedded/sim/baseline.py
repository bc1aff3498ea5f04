"""Linear nearest-neighbour platoon laws (the comparison baseline of the paper's Section V-B).

The double-integrator laws of the platoon literature (e.g. Hao and Barooah), for
``p_i'' = a_i``:

* PF: ``a_i = kp (p_{i-1} - p_i - Delta_i) + kv (v_{i-1} - v_i)``
* BD: ``a_i = kp (e_i - e_{i+1}) + kv ((v_{i-1} - v_i) - (v_i - v_{i+1}))``, the last vehicle
  keeps only its own terms,

applied to the nonlinear vehicles through feedback linearisation with a wrong model:
``u_i = m_hat_i a_i - f_hat_i(v_i)``, where mass and drag coefficients are each off by a factor
drawn from ``[1 - model_error, 1 + model_error]`` (the disturbance is not compensated). These
need the neighbours' speeds, which PPC does not.
"""

from __future__ import annotations

import numpy as np

from ppc_embedded.config import PlatoonConfig
from ppc_embedded.sim.models import DynamicVehicles, Plant

__all__ = ["LINEAR_GAINS", "LinearBaseline"]

# Tuned once at N = 10 on the Section V-A scenario at 1 kHz, seed 1, by `ppc compare
# --tune-baseline --rate 1000`: grid kp in {1, 2, 4, ..., 64}, kv in {2, 4, ..., 64}, minimising
# E_ts + E_ss among the gains that keep the gaps within limits and |u| <= 30 kN. Measured
# (2026-12-13): PF best kp = 64, kv = 64 (E_ts = 0.0155, E_ss = 0.645); BD best kp = 64,
# kv = 64 (E_ts = 0.314, E_ss = 26.0). Both sit at the grid's corner: larger gains keep
# improving E at N = 10; the grid stops at an 8 rad/s position loop, a realistic bandwidth for
# a vehicle's longitudinal control.
LINEAR_GAINS = {"pf": (64.0, 64.0), "bd": (64.0, 64.0)}


class LinearBaseline:
    """Batch controller with the simulator's ``step(t, front, rear, speeds)`` interface."""

    def __init__(
        self,
        config: PlatoonConfig,
        plant: Plant,
        kp: float,
        kv: float,
        model_error: float = 0.15,
        seed: int = 0,
    ) -> None:
        if not isinstance(plant.followers, DynamicVehicles):
            raise ValueError("the linear baseline needs the dynamic (force) vehicle model")
        rng = np.random.default_rng([seed, 2])
        n = config.vehicles
        vehicles = plant.followers

        def wrong(x):
            return x * rng.uniform(1.0 - model_error, 1.0 + model_error, n)

        self.mass = wrong(vehicles.mass)
        self.drag = DynamicVehicles(
            self.mass, wrong(vehicles.drag_linear), wrong(vehicles.drag_quadratic), 0.0, 0.0, 0.0
        ).drag
        self.desired = np.array([f.desired_gap for f in config.funnels])
        self.kp, self.kv = kp, kv
        self.bidirectional = config.architecture == "bd"
        self.plant = plant
        self.flags = np.zeros(n, dtype=np.int64)
        self.output_limit = config.output_limit

    def step(self, t, front_gaps, rear_gaps, speeds) -> np.ndarray:
        v = self.plant.v  # the neighbours' speeds (relative-speed sensors)
        e = front_gaps - self.desired
        de = v[:-1] - v[1:]
        accel = self.kp * e + self.kv * de
        if self.bidirectional:
            accel[:-1] -= self.kp * e[1:] + self.kv * de[1:]
        force = self.mass * accel - self.drag(speeds)
        return np.clip(force, -self.output_limit, self.output_limit)
