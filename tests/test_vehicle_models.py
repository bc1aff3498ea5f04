"""simulation.vehicle response models: dead time, second order, limits, defaults, validation."""

import dataclasses
import math

import numpy as np
import pytest

from ppc_embedded.config import ConfigError, parse_config
from ppc_embedded.sim.models import Plant, build_plant, slew, speed_response
from ppc_embedded.sim.scenario import VehicleSpec, simulation_spec

STEP = np.arange(0.0, 8.0, 0.01)


def step_command(at: float = 1.0, to: float = 1.0) -> np.ndarray:
    return np.where(at - 1e-12 <= STEP, to, 0.0)


def test_dead_time_delays_the_response_exactly():
    base = speed_response(VehicleSpec(max_speed=5.0), STEP, step_command())
    late = speed_response(VehicleSpec(max_speed=5.0, dead_time=0.3), STEP, step_command())
    assert np.all(late[STEP <= 1.3 + 1e-9] == 0.0) and late[STEP > 1.31][0] > 0
    np.testing.assert_allclose(late[130:], base[100:-30], atol=1e-12)


def test_dead_time_between_ticks_splits_the_step():
    """0.275 s at 20 Hz: the delayed step starts inside a tick, exactly as on a fine grid."""
    t = np.arange(0.0, 4.0, 0.05)
    vehicle = VehicleSpec(max_speed=5.0, dead_time=0.275, motor_lag=0.4)
    coarse = speed_response(vehicle, t, np.where(t >= 1.0, 1.0, 0.0))
    exact = np.where(t > 1.275, 1.0 - np.exp(-(t - 1.275) / 0.4), 0.0)
    np.testing.assert_allclose(coarse, exact, atol=2e-5)


@pytest.mark.parametrize("zeta", [0.2, 0.36, 0.6])
def test_second_order_overshoot_matches_theory(zeta):
    vehicle = VehicleSpec(max_speed=5.0, response="second", natural_frequency=4.0, damping=zeta)
    v = speed_response(vehicle, STEP, step_command())
    assert v.max() == pytest.approx(1 + math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), 1e-3)
    peak_time = STEP[np.argmax(v)] - 1.0
    assert peak_time == pytest.approx(math.pi / (4.0 * math.sqrt(1 - zeta**2)), abs=0.011)


def test_deceleration_limit_and_stop_at_zero():
    command = np.where(STEP < 4.0, 2.0, 0.0)
    vehicle = VehicleSpec(max_speed=5.0, motor_lag=0.05, max_decel=1.0, dead_time=0.0)
    v = speed_response(vehicle, STEP, command, v0=2.0)
    slope = np.diff(v) / np.diff(STEP)
    assert slope.min() == pytest.approx(-1.0, rel=0.02)  # 2 m/s -> 0 in about 2 s
    assert v[STEP >= 5.0][0] == pytest.approx(1.0, abs=0.06)
    assert abs(v[-1]) < 1e-3
    second = dict(response="second", natural_frequency=3.0, damping=0.3, max_speed=5.0)
    through = speed_response(VehicleSpec(**second), STEP, command, v0=2.0)
    stops = speed_response(VehicleSpec(**second, stop_at_zero=True), STEP, command, v0=2.0)
    assert through.min() < -0.5 and stops.min() == 0.0


def test_acceleration_limit_and_speed_limit():
    vehicle = VehicleSpec(max_speed=1.5, motor_lag=0.01, max_accel=0.5)
    v = speed_response(vehicle, STEP, step_command(to=3.0))
    assert (np.diff(v) / 0.01).max() == pytest.approx(0.5, rel=0.02) and v.max() <= 1.5


def test_a_stop_ends_in_coasting_below_stop_speed():
    """ArduPilot's stop controller: braking at the decel limit until ATC_STOP_SPEED, then the
    motor is cut and the speed decays with coast_time (measured on SITL: 0.1 m/s, 2 s)."""
    command = np.where(STEP < 2.0, 1.0, 0.0)
    vehicle = VehicleSpec(
        max_speed=5.0,
        motor_lag=0.05,
        max_decel=1.0,
        stop_at_zero=True,
        stop_speed=0.1,
        coast_time=2.0,
    )
    v = speed_response(vehicle, STEP, command, v0=1.0)
    start = np.searchsorted(STEP, 3.0 - 1e-9)  # the slewed set-point reaches 0 at 3 s
    assert 0.0 < v[start] <= 0.1 and v[start - 20] > v[start] + 0.015  # braking, then not
    later = STEP[start:] - STEP[start]
    np.testing.assert_allclose(v[start:], v[start] * np.exp(-later / 2.0), rtol=1e-3)
    assert v.min() >= 0.0
    dead = dataclasses.replace(vehicle, stop_speed=0.0, coast_time=math.nan)
    assert speed_response(dead, STEP, command, v0=1.0)[-1] < 1e-12  # no creeping without it


def test_a_vehicle_that_never_reverses_takes_negative_set_points_as_zero():
    command = np.where(STEP < 2.0, 1.0, -1.0)
    forward = VehicleSpec(max_speed=5.0, motor_lag=0.1, max_decel=2.0, reverse=False)
    v = speed_response(forward, STEP, command, v0=1.0)
    assert v.min() >= 0.0 and v[-1] < 1e-3
    assert speed_response(dataclasses.replace(forward, reverse=True), STEP, command)[-1] < -0.9
    assert not forward.paper


def test_slew_through_zero_decelerates_then_accelerates():
    r = slew(np.array([1.0]), np.array([-1.0]), 1.5, rise=0.5, fall=2.0)
    assert r[0] == pytest.approx(-0.5)  # 0.5 s at 2 m/s^2 to zero, then 1 s at 0.5 m/s^2


def _paper_plant_step(plant: Plant, h: float, command: np.ndarray) -> None:
    """The plant's RK4 step before simulation.vehicle had response keys (command held)."""
    accel, speed = plant.followers.acceleration, plant.leader.speed
    t, p, v = plant.t, plant.p, plant.v
    v0, v0_mid, v0_end = speed(t), speed(t + 0.5 * h), speed(t + h)
    follower = v[1:]
    k1 = accel(t, follower, command)
    v2 = follower + (0.5 * h) * k1
    k2 = accel(t + 0.5 * h, v2, command)
    v3 = follower + (0.5 * h) * k2
    k3 = accel(t + 0.5 * h, v3, command)
    v4 = follower + h * k3
    k4 = accel(t + h, v4, command)
    p[0] += (h / 6.0) * (v0 + 4.0 * v0_mid + v0_end)
    p[1:] += (h / 6.0) * (follower + 2.0 * (v2 + v3) + v4)
    v[1:] = follower + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    v[0] = v0_end
    plant.t = t + h


@pytest.mark.parametrize("name", ["paper_pf", "robots"])
def test_defaults_are_the_paper_vehicles_bit_for_bit(name, request):
    config = request.getfixturevalue(name)
    plant, _ = build_plant(config)
    reference, _ = build_plant(config)
    rng = np.random.default_rng(3)
    scale = 20000.0 if config.mode == "dynamic" else 0.6
    for _ in range(200):
        command = rng.uniform(-scale, scale, config.vehicles)
        plant.advance(0.01, command)
        _paper_plant_step(reference, 0.01, command)
    assert np.array_equal(plant.p, reference.p) and np.array_equal(plant.v, reference.v)


def test_dynamic_actuator_lag_dead_time_and_force_rate(paper_pf):
    def final_speed(**vehicle):
        config = paper_pf.replace(
            "simulation", vehicle={"disturbance_amplitude": 0.0, "mass": 1000.0, **vehicle}
        )
        plant, _ = build_plant(config)
        force = np.full(config.vehicles, 1000.0)
        for _ in range(100):
            plant.advance(0.01, force)
        return plant.v[1], plant.actuation.z

    free, _ = final_speed()
    delayed, _ = final_speed(dead_time=0.5)
    lagged, applied = final_speed(actuator_lag=0.5)
    limited, _ = final_speed(force_rate=1000.0)
    assert free > lagged > 0 and free > limited > 0 and free > delayed
    assert applied[0] == pytest.approx(1000 * (1 - math.exp(-2)), rel=1e-3)
    assert delayed == pytest.approx(final_speed(dead_time=0.5)[0])  # deterministic


@pytest.mark.parametrize(
    ("vehicle", "key"),
    [
        ({"dead_time": -0.1}, "dead_time"),
        ({"dead_time": float("nan")}, "dead_time"),
        ({"response": "third"}, "response"),
        ({"response": "second", "damping": 0.5}, "natural_frequency"),
        ({"response": "second", "natural_frequency": 3, "damping": 0}, "damping"),
        ({"natural_frequency": 3}, "natural_frequency"),
        ({"lead_time": 1.0}, "lead_time"),
        ({"max_accel": 0}, "max_accel"),
        ({"max_decel": "fast"}, "max_decel"),
        ({"stop_at_zero": 1}, "stop_at_zero"),
        ({"stop_speed": 0.1, "coast_time": 2.0}, "stop_speed"),  # needs stop_at_zero
        ({"stop_at_zero": True, "stop_speed": 0.1}, "coast_time"),  # required
        ({"stop_at_zero": True, "coast_time": 2.0}, "coast_time"),  # needs stop_speed > 0
        ({"stop_at_zero": True, "stop_speed": -0.1, "coast_time": 2.0}, "stop_speed"),
        ({"stop_at_zero": True, "stop_speed": 0.1, "coast_time": 0}, "coast_time"),
        ({"reverse": "no"}, "reverse"),
        ({"actuator_lag": 0.1}, "actuator_lag"),
        ({"force_rate": 10.0}, "force_rate"),
    ],
)
def test_kinematic_vehicle_errors(robots, vehicle, key):
    config = parse_config({**robots.raw, "simulation": {"vehicle": vehicle}}, "r.yaml")
    with pytest.raises(ConfigError, match=rf"r\.yaml: simulation\.vehicle\.{key}: "):
        simulation_spec(config)


@pytest.mark.parametrize(
    ("vehicle", "key"),
    [
        ({"actuator_lag": -1}, "vehicle.actuator_lag"),
        ({"force_rate": 0}, "vehicle.force_rate"),
        ({"max_accel": 1.0}, "vehicle.max_accel"),
        ({"response": "second"}, "vehicle.response"),
    ],
)
def test_dynamic_vehicle_errors(paper_pf, vehicle, key):
    config = parse_config({**paper_pf.raw, "simulation": {"vehicle": vehicle}}, "p.yaml")
    with pytest.raises(ConfigError, match=rf"p\.yaml: simulation\.{key}: "):
        simulation_spec(config)


def test_accurate_integrator_refuses_response_models(robots):
    simulation = {"integrator": "accurate", "vehicle": {"dead_time": 0.1}}
    config = parse_config({**robots.raw, "simulation": simulation}, "r.yaml")
    with pytest.raises(ConfigError, match=r"simulation\.integrator: accurate needs"):
        simulation_spec(config)
