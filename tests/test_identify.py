"""ppc identify: readers (CSV, node --csv, .tlog), the fit, the YAML section and the plot."""

import math
import struct

import numpy as np
import pytest
import yaml

from ppc_embedded.config import ConfigError, parse_config
from ppc_embedded.sim import identify
from ppc_embedded.sim.models import speed_response
from ppc_embedded.sim.scenario import VehicleSpec, simulation_spec
from tests.conftest import ROOT

TRACE = ROOT / "tests" / "data" / "ardupilot-rover-sitl-speed-steps.csv"
TRUE = VehicleSpec(dead_time=0.2, motor_lag=0.4, max_decel=0.8, max_speed=1e6)


def synthetic(duration: float = 12.0, rate: float = 20.0):
    t = np.arange(0.0, duration, 1.0 / rate)
    command = np.select([t < 1, t < 5, t < 8], [0.0, 1.5, 0.5], 0.0)
    return t, command, speed_response(TRUE, t, command)


def check_first_order(fit):
    assert fit.structure == "first" and fit.rms < 0.005
    p = fit.parameters()
    assert p["dead_time"] == pytest.approx(0.2, abs=1e-9)
    assert p["motor_lag"] == pytest.approx(0.4, rel=0.05)
    assert p["max_decel"] == pytest.approx(0.8, rel=0.05)


def test_the_ardupilot_trace_is_reproduced_within_5_cm_per_s(tmp_path):
    """The acceptance test of issue 12: RMS speed error < 0.05 m/s on the recorded samples."""
    recording = identify.read_recording(TRACE)
    (fit,) = identify.identify(recording, structures=("second-stop",), generations=30)
    model = speed_response(fit.vehicle, recording.t, recording.command)
    rms = math.sqrt(np.mean((model - recording.speed) ** 2))
    assert rms < 0.05 and fit.rms < 0.05
    p = fit.parameters()
    assert 0.1 <= p["dead_time"] <= 0.35  # the README: about 0.3 s until the speed moves
    assert 0.8 < p["max_decel"] < 1.5  # deceleration limited to about 1 m/s^2
    section = yaml.safe_load(identify.vehicle_yaml([fit], recording, max_speed=2.5))
    config = parse_config({**_robots_raw(), "simulation": section["simulation"]}, "id.yaml")
    assert simulation_spec(config).vehicle.stop_at_zero
    png = identify.plot_fit(fit, recording, tmp_path / "fit.png")
    assert png.stat().st_size > 10_000


def _robots_raw():
    return yaml.safe_load((ROOT / "config" / "ir_robots.yaml").read_text())


def test_first_order_parameters_are_recovered_from_a_csv_and_picked(tmp_path, capsys):
    t, command, speed = synthetic()
    path = tmp_path / "log.csv"
    np.savetxt(
        path, np.column_stack([t, command, speed]), delimiter=",", header="time,u,v", comments=""
    )
    out = tmp_path / "vehicle.yaml"
    code = identify.run(
        _args(path, columns="time,u,v", structures="first,second", out=out, plot=tmp_path / "p.png")
    )
    assert code == 0 and (tmp_path / "p.png").exists()
    text = out.read_text()
    assert "first" in text.splitlines()[2] and "<- chosen" in text.splitlines()[2]
    section = yaml.safe_load(text)["simulation"]["vehicle"]
    assert section["motor_lag"] == pytest.approx(0.4, rel=0.05)
    assert section["max_accel"] is None  # not limited: reported as unlimited


def _args(log, **kw):
    parser = identify.argparse.ArgumentParser()
    identify.add_arguments(parser)
    argv = [str(log)]
    for key, value in kw.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    return parser.parse_args([*argv, "--generations", "15"])


def test_node_csv_layouts(tmp_path):
    t, command, speed = synthetic()
    old = tmp_path / "node.csv"
    rows = ["t,state,front,rear,speed,command,flags,margin", "0.0,waiting,,,,0.0,0,nan"]
    rows += [
        f"{a + 0.05},engaged,2.0,,{v},{u},0,0.5" for a, u, v in zip(t, command, speed, strict=False)
    ]
    old.write_text("\n".join(rows) + "\n")
    recording = identify.read_recording(old)
    assert len(recording.t) == len(t) and recording.t[0] == 0.0
    run_file = tmp_path / "run.csv"
    rows = ["t,p0,p1,p2,v0,v1,v2,gap1,gap2,u1,u2,flags1,flags2"]
    rows += [
        f"{a},nan,0,nan,nan,nan,{v},nan,1,nan,{u},-1,0"
        for a, u, v in zip(t, command, speed, strict=False)
    ]
    run_file.write_text("\n".join(rows) + "\n")
    recording = identify.read_recording(run_file)
    np.testing.assert_array_equal(recording.command, command)
    (fit,) = identify.identify(recording, structures=("first",), generations=15)
    check_first_order(fit)


def _tlog(path, t, command, speed, frame):
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1)
    yaw = 0.7  # heading: the speed is (vx, vy) projected on it
    with open(path, "wb") as file:

        def write(stamp, msg):
            file.write(struct.pack(">Q", round(stamp * 1e6)) + msg.pack(mav))

        for a, u, v in zip(t, command, speed, strict=False):
            write(100 + a, mavlink.MAVLink_attitude_message(0, 0.0, 0.0, yaw, 0.0, 0.0, 0.0))
            vx, vy = (
                (u, 0.0)
                if frame == mavlink.MAV_FRAME_BODY_NED
                else (u * math.cos(yaw), u * math.sin(yaw))
            )
            write(
                100 + a,
                mavlink.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, frame, 3527, 0, 0, 0, vx, vy, 0, 0, 0, 0, 0, 0
                ),
            )
            write(
                100 + a + 0.01,
                mavlink.MAVLink_local_position_ned_message(
                    0, 0, 0, 0, v * math.cos(yaw), v * math.sin(yaw), 0.0
                ),
            )


@pytest.mark.parametrize("frame", ["MAV_FRAME_BODY_NED", "MAV_FRAME_LOCAL_NED"])
def test_tlog(tmp_path, frame):
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    t, command, speed = synthetic()
    path = tmp_path / "flight.tlog"
    _tlog(path, t, command, speed, getattr(mavlink, frame))
    recording = identify.read_recording(path)
    np.testing.assert_allclose(recording.speed, speed, atol=1e-5)
    np.testing.assert_allclose(recording.command, command, atol=1e-5)
    (fit,) = identify.identify(recording, structures=("first",), generations=15)
    check_first_order(fit)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("a,b,c\n1,2,3\n", "no columns t, cmd_vx, vx_body"),
        ("t,cmd_vx,vx_body\n0,0,0\n", "fewer than 10 samples"),
        ("t,cmd_vx,vx_body\n" + "1,0,0\n" * 12, "strictly increasing"),
    ],
)
def test_bad_logs_are_config_errors(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(ConfigError, match=message):
        identify.read_recording(path)
    with pytest.raises(ConfigError, match="cannot read"):
        identify.read_recording(tmp_path / "missing.csv")
    with pytest.raises(ConfigError, match="no such file"):
        identify.read_recording(tmp_path / "missing.tlog")


def test_a_coasting_stop_is_recovered():
    """ArduPilot's stop controller (brake to ATC_STOP_SPEED, then coast): second-coast finds
    stop_speed and coast_time, and beats second-stop on it by far."""
    true = VehicleSpec(
        response="second",
        natural_frequency=1.4,
        damping=0.5,
        lead_time=0.8,
        max_decel=1.0,
        stop_at_zero=True,
        stop_speed=0.1,
        coast_time=2.0,
        max_speed=1e6,
    )
    t = np.arange(0.0, 30.0, 0.05)
    command = np.select([t < 1, t < 6, t < 14, t < 19], [0.0, 0.5, 0.0, 1.0], 0.0)
    recording = identify.Recording(t, command, speed_response(true, t, command), "synthetic")
    fits = identify.identify(
        recording, structures=("second-stop", "second-coast"), generations=100, max_dead_time=0.0
    )
    coast = next(f for f in fits if f.structure == "second-coast")
    stop = next(f for f in fits if f.structure == "second-stop")
    assert fits[0] is coast and coast.rms < 0.1 * stop.rms
    p = coast.parameters()
    assert p["stop_speed"] == pytest.approx(0.1, abs=0.02)
    assert p["coast_time"] == pytest.approx(2.0, rel=0.2)


def test_live_step_test_survives_the_start_up_reverts(tmp_path):
    """``ppc identify mavlink`` at power-up on the emulated ArduPilot, which boots as SITL does
    (GUIDED accepted while INITIALISING and undone, then the RC mode switch): it refuses to arm
    without --arm, then steps, stops, and its --tlog gives the same recording."""
    from bridges.mavlink.autopilot import RoverParams
    from bridges.mavlink.plant import MavlinkRoverPlant
    from ppc_embedded.config import load_config

    config = load_config(ROOT / "config" / "ardupilot_rover_20hz.yaml").replace(vehicles=1)
    plant = MavlinkRoverPlant(config, clock="realtime", params=RoverParams(wp_speed=2.0))
    plant.start()  # boots now: the step tests below connect during its start-up
    try:
        url = plant.urls[0]
        options = dict(steps=(0.6,), hold=3.0, max_speed=1.0, max_distance=20.0, log=len)
        with pytest.raises(identify.StepTestFault, match="pass --arm"):
            identify.step_test(url, arm=False, **options)
        with pytest.raises(identify.StepTestFault, match="max-distance"):
            identify.step_test(url, arm=True, **{**options, "max_distance": 0.3})
        tlog = tmp_path / "steps.tlog"
        recording = identify.step_test(url, arm=True, tlog=tlog, **options)
    finally:
        plant.stop()
    assert set(recording.command) == {0.0, 0.6}
    assert 0.5 < recording.speed.max() < 1.0 and abs(recording.speed[-1]) < 0.1
    from_tlog = identify.read_tlog(tlog)
    assert set(np.round(from_tlog.command, 6)) == {0.0, 0.6}  # float32 in the frames
    assert np.max(from_tlog.speed) == pytest.approx(recording.speed.max(), abs=1e-5)
    (fit,) = identify.identify(recording, structures=("second-stop",), generations=15)
    assert fit.rms < 0.08  # wall-clock stamps of a real-time plant on a loaded machine


SITL_STEPS = ROOT / "tests" / "data" / "sitl"


def test_the_dataflash_log_agrees_with_the_tlog_of_a_sitl_step_test():
    """``ppc identify mavlink`` at power-up on ArduPilot Rover SITL (benchmarks/sitl_identify.py
    --keep): its --tlog and the autopilot's own DataFlash log of the same run, trimmed, give the
    same model (and the trace's: wn 1.425, zeta 0.517, lead 0.787, limits ~1 m/s^2)."""
    tlog = identify.read_recording(SITL_STEPS / "sitl-steps.tlog")
    dataflash = identify.read_recording(SITL_STEPS / "sitl-steps.bin")
    assert np.median(np.diff(dataflash.t)) == pytest.approx(0.02, abs=0.002)  # PIDA, 50 Hz
    assert set(np.round(dataflash.command, 3)) == {0.0, 0.5, 1.0}
    fits = [
        identify.identify(r, structures=("second-stop",), generations=40, step=0.05)[0].parameters()
        for r in (tlog, dataflash)
    ]
    a, b = fits
    assert a["natural_frequency"] == pytest.approx(b["natural_frequency"], rel=0.05)
    assert a["damping"] == pytest.approx(b["damping"], rel=0.1)
    assert a["lead_time"] == pytest.approx(b["lead_time"], rel=0.15)
    for key in ("max_accel", "max_decel"):
        assert a[key] == pytest.approx(b[key], rel=0.1)
    assert abs(a["dead_time"] - b["dead_time"]) <= 0.06
    assert b["natural_frequency"] == pytest.approx(1.425, rel=0.05)


def test_a_log_without_guided_targets_is_a_config_error(tmp_path):
    path = tmp_path / "empty.bin"
    path.write_bytes(b"\xa3\x95\x80" + bytes(86))  # one FMT record, nothing else
    with pytest.raises(ConfigError, match=r"no GUIDED speed targets|not a DataFlash log"):
        identify.read_recording(path)
