"""``ppc identify LOG``: fit a kinematic vehicle's ``simulation.vehicle`` speed response to a log.

The log holds the speed set-points sent and the speeds measured:

* a CSV of ``t, command, speed`` columns (``--columns``, default ``t,cmd_vx,vx_body`` as in
  ``ardupilot-rover-sitl-speed-steps.csv``); a CSV without those columns is read as the MAVLink
  node's ``--csv``: the run-file layout (``u{i}``, ``v{i}`` of the node's vehicle ``i``) or the
  older ``t, state, front, rear, speed, command, ...`` layout;
* a MAVLink telemetry log (``.tlog``, read with pymavlink): ``SET_POSITION_TARGET_LOCAL_NED``
  ``vx`` is the command (body frames; a local-frame set-point is projected on the heading), the
  speed is ``LOCAL_POSITION_NED`` ``(vx, vy)`` projected on ``ATTITUDE`` yaw;
* ArduPilot Rover's own DataFlash log (``.bin``, pymavlink's DFReader): ``GUIP.vX`` (the
  GUIDED speed target, logged when the set-point arrives) is the command, ``PIDA.Act`` (the
  forward speed the speed controller measures, 50 Hz; else ``THR.Speed``, 10 Hz) the speed,
  both on the autopilot's clock.

The fit (:func:`identify`): the log is resampled on a uniform grid (``--step``, default the
median sample period; the command held, the speed interpolated); every candidate model is
simulated on the recorded command by the plant's own :func:`~ppc_embedded.sim.models.
speed_response` and scored by the RMS of its speed error. The dead time is searched on the
grid's multiples up to ``--max-dead-time``, the continuous parameters by differential evolution
(scipy, a whole population simulated at once) and polished by least squares. Three structures
compete: first order (``motor_lag``), second order (``natural_frequency``, ``damping``,
``lead_time``), second order stopping at a zero set-point and the same ending its stops in a
coast below ``stop_speed`` (``coast_time``: ArduPilot's ATC_STOP_SPEED), each with
``max_accel`` and ``max_decel``; the smallest residual wins (a simpler structure within 10% of
it wins instead). Output: the ``simulation.vehicle`` YAML with every structure's residual as
comments (``--out``, else stdout) and a PNG of measured vs model.

``ppc identify mavlink --url URL [--arm]`` records the log itself (:func:`step_test`, pymavlink):
GUIDED, armed only with ``--arm`` (the node's start-up rules: :mod:`bridges.mavlink.engage`),
speed steps (``--steps``, each ``--hold`` s, bounded by
``--step-max-speed``) as body-frame velocity set-points at 20 Hz; it stops with zero set-points
(and disarms what it armed) at the end, on a lost heartbeat, a mode or arming change, more than
``--max-distance`` travelled, an overspeed, or Ctrl-C.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ppc_embedded.config import ConfigError
from ppc_embedded.sim.models import speed_response
from ppc_embedded.sim.scenario import VehicleSpec

__all__ = [
    "STRUCTURES",
    "Fit",
    "Recording",
    "StepTestFault",
    "add_arguments",
    "identify",
    "log_source",
    "read_csv",
    "read_dataflash",
    "read_recording",
    "read_tlog",
    "run",
    "step_test",
    "vehicle_yaml",
]

FREE_SPEED = 1e6  # m/s: |v| limit during the fit (not identifiable from the log)
STRUCTURES = ("first", "second", "second-stop", "second-coast")  # simplest first
SIMPLER = 1.1  # a simpler structure wins unless a richer one cuts the RMS by more than 10%
# bounds of the continuous parameters per structure
BOUNDS = {
    "first": {"motor_lag": (0.01, 5.0)},
    "second": {"natural_frequency": (0.2, 30.0), "damping": (0.05, 3.0), "lead_time": (0.0, 5.0)},
    "second-coast": {
        "natural_frequency": (0.2, 30.0),
        "damping": (0.05, 3.0),
        "lead_time": (0.0, 5.0),
        "stop_speed": (0.0, 0.5),
        "coast_time": (0.1, 20.0),
    },
}
# the limits are fitted as their inverses [s^2/m], so that 0 (unlimited) is reachable
LIMITS = {"max_accel": (0.0, 20.0), "max_decel": (0.0, 20.0)}


@dataclass(frozen=True)
class Recording:
    t: np.ndarray  # s
    command: np.ndarray  # m/s, the set-point in force from t[k]
    speed: np.ndarray  # m/s, measured at t[k]
    source: str

    def resampled(self, step: float) -> Recording:
        """On a uniform grid of ``step`` s from t[0]: command held, speed interpolated."""
        t = np.arange(self.t[0], self.t[-1] + 1e-9, step)
        held = np.searchsorted(self.t, t + 1e-9, side="right") - 1
        return Recording(t, self.command[held], np.interp(t, self.t, self.speed), self.source)


@dataclass(frozen=True)
class Fit:
    structure: str
    vehicle: VehicleSpec
    rms: float  # m/s, on the resampled log
    step: float  # s, the resampling grid

    def parameters(self) -> dict[str, float | str | bool | None]:
        """The ``simulation.vehicle`` keys of this fit (``None``: unlimited, i.e. a limit that
        slews the log's largest command step within one grid step)."""
        v = self.vehicle
        found: dict[str, float | str | bool | None] = {"dead_time": round(v.dead_time, 6)}
        if v.response == "first":
            found["motor_lag"] = float(v.motor_lag)
        else:
            found["response"] = "second"
            for key in ("natural_frequency", "damping", "lead_time"):
                found[key] = float(getattr(v, key))
        for key in LIMITS:
            value = float(getattr(v, key))
            found[key] = None if math.isinf(value) else value
        if v.stop_at_zero:
            found["stop_at_zero"] = True
        if v.stop_speed > 0:
            found["stop_speed"] = float(v.stop_speed)
            found["coast_time"] = float(v.coast_time)
        return found


def _finite_rows(t, command, speed, source: str) -> Recording:
    t, command, speed = (np.asarray(x, dtype=float) for x in (t, command, speed))
    keep = np.isfinite(t) & np.isfinite(command) & np.isfinite(speed)
    t, command, speed = t[keep], command[keep], speed[keep]
    if len(t) < 10:
        raise ConfigError(f"{source}: fewer than 10 samples with a command and a speed")
    if np.any(np.diff(t) <= 0):
        raise ConfigError(f"{source}: times must be strictly increasing")
    return Recording(t - t[0], command, speed, source)


def _number(text: str) -> float:
    try:
        return float(text) if text.strip() else math.nan
    except ValueError:
        return math.nan


def read_csv(
    path: str | Path,
    columns: tuple[str, str, str] = ("t", "cmd_vx", "vx_body"),
    *,
    vehicle: int | None = None,
) -> Recording:
    """A ``t, command, speed`` CSV, or the MAVLink node's ``--csv`` (module doc)."""
    source = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as file:
            rows = list(csv.reader(file))
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from exc
    if not rows:
        raise ConfigError(f"{source}: empty")
    header = [name.strip() for name in rows[0]]
    if not set(columns) <= set(header):
        columns = _node_columns(header, rows[1:], vehicle, source, columns)
    index = [header.index(name) for name in columns]
    values = np.array(
        [[_number(row[k]) if k < len(row) else math.nan for k in index] for row in rows[1:]]
    ).reshape(-1, 3)
    return _finite_rows(values[:, 0], values[:, 1], values[:, 2], source)


def _node_columns(header, rows, vehicle, source, wanted) -> tuple[str, str, str]:
    if {"t", "command", "speed"} <= set(header):
        return ("t", "command", "speed")
    commands = [name for name in header if name.startswith("u") and name[1:].isdigit()]
    if vehicle is None:  # the node's run file: the one vehicle whose commands were recorded
        k = {name: header.index(name) for name in commands}
        used = [n for n in commands if any(math.isfinite(_number(r[k[n]])) for r in rows)]
        if len(used) == 1:
            vehicle = int(used[0][1:])
    if vehicle is not None and {f"u{vehicle}", f"v{vehicle}", "t"} <= set(header):
        return ("t", f"u{vehicle}", f"v{vehicle}")
    raise ConfigError(
        f"{source}: no columns {', '.join(wanted)} (--columns), and not a node --csv "
        "(t, command, speed or one vehicle's u{i}, v{i}; --vehicle)"
    )


def log_source(path: str | Path, kind: str) -> str:
    """``path`` of a log pymavlink is to read (``kind``: ".tlog", ".bin"), or one clear error
    when pymavlink or the file is missing."""
    try:
        import pymavlink  # noqa: F401
    except ImportError as exc:
        raise ConfigError(
            f"reading a {kind} needs pymavlink ({exc}): pip install pymavlink"
        ) from None
    if not Path(path).is_file():
        raise ConfigError(f"{path}: no such file")
    return str(path)


def read_tlog(path: str | Path) -> Recording:
    """A MAVLink telemetry log: set-point vx as the command, the heading speed as the speed."""
    source = log_source(path, ".tlog")
    from pymavlink import mavutil

    body_frames = {
        mavutil.mavlink.MAV_FRAME_BODY_NED,
        mavutil.mavlink.MAV_FRAME_BODY_OFFSET_NED,
        getattr(mavutil.mavlink, "MAV_FRAME_BODY_FRD", -1),
    }
    log = mavutil.mavlink_connection(source, dialect="ardupilotmega")
    types = ["SET_POSITION_TARGET_LOCAL_NED", "LOCAL_POSITION_NED", "ATTITUDE"]
    yaw, command, started = math.nan, 0.0, None
    t, commands, speeds = [], [], []
    try:
        while (msg := log.recv_match(type=types)) is not None:
            kind, stamp = msg.get_type(), float(getattr(msg, "_timestamp", math.nan))
            if kind == "ATTITUDE":
                yaw = msg.yaw
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                if msg.coordinate_frame in body_frames:
                    command = msg.vx
                else:
                    command = msg.vx * math.cos(yaw) + msg.vy * math.sin(yaw)
                started = stamp if started is None else started
            elif started is not None and math.isfinite(yaw):
                t.append(stamp)
                commands.append(command)
                speeds.append(msg.vx * math.cos(yaw) + msg.vy * math.sin(yaw))
    finally:
        log.close()
    return _finite_rows(t, commands, speeds, source)


def read_dataflash(path: str | Path) -> Recording:
    """ArduPilot's DataFlash log of a GUIDED run: ``GUIP.vX`` as the command (held from its
    arrival), ``PIDA.Act`` (else ``THR.Speed``) as the speed, on the autopilot's clock."""
    source = log_source(path, ".bin")
    from pymavlink import DFReader

    try:
        log = DFReader.DFReader_binary(source)
    except Exception as exc:  # DFReader raises what its parser meets: report, do not trace
        raise ConfigError(f"{source}: not a DataFlash log ({exc})") from None
    targets, speeds = [], {"PIDA": [], "THR": []}
    while (msg := log.recv_match(type=["GUIP", "PIDA", "THR"])) is not None:
        kind, stamp = msg.get_type(), msg.TimeUS / 1e6
        if kind == "GUIP":
            targets.append((stamp, msg.vX))
        else:
            speeds[kind].append((stamp, msg.Act if kind == "PIDA" else msg.Speed))
    samples = speeds["PIDA"] or speeds["THR"]
    if not targets or not samples:
        raise ConfigError(
            f"{source}: no GUIDED speed targets (GUIP) or no speeds (PIDA, THR) in the log"
        )
    arrivals = np.array([stamp for stamp, _ in targets])
    t = np.array([stamp for stamp, _ in samples])
    keep = t >= arrivals[0]
    held = np.searchsorted(arrivals, t[keep], side="right") - 1
    command = np.array([value for _, value in targets])[held]
    speed = np.array([value for _, value in samples])[keep]
    return _finite_rows(t[keep], command, speed, source)


GUIDED = 15  # ArduPilot Rover custom mode
FORWARD_VELOCITY = 3527  # type_mask: vx, vy, vz used (yaw and yaw rate ignored), as the node


class StepTestFault(RuntimeError):
    """The live step test stopped before its end (the reason is the message)."""


def step_test(
    url: str,
    *,
    steps: tuple[float, ...],
    hold: float,
    arm: bool,
    max_speed: float,
    max_distance: float,
    rate: float = 20.0,
    deadline: float = 120.0,
    target_system: int | None = None,
    tlog: str | Path | None = None,
    log=print,
) -> Recording:
    """Speed steps over MAVLink (pymavlink): GUIDED (and armed only with ``arm``), each of
    ``steps`` [m/s] held ``hold`` s between zero set-points, body-frame velocity set-points at
    ``rate``. Getting there follows the node's rules (:func:`bridges.mavlink.engage.engage`):
    nothing is asked before the autopilot's start-up has ended, and a mode or arming counts once
    it has held, so the reverts of ArduPilot's start-up are asked again, within ``deadline`` s.
    ``target_system``: the autopilot to test where others' heartbeats are routed to the link
    too. ``tlog``: every frame both ways, as a telemetry log. Stops (zero set-points, then disarm
    if it armed) at the end, on any fault (lost heartbeat, mode or arming change,
    ``max_distance`` travelled, speed above ``max_speed`` + 0.5 m/s) and on Ctrl-C; a fault
    raises :class:`StepTestFault` after the stop."""
    from pymavlink import mavutil

    from bridges.mavlink.engage import EngageError, engage

    if not all(0 <= step <= max_speed for step in steps):
        raise ConfigError(f"--steps must lie in [0, --max-speed {max_speed:g}], got {steps}")
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    mav = conn.mav
    log_file = open(tlog, "wb") if tlog is not None else None  # noqa: SIM115 (closed below)

    def record(msg) -> None:  # a tlog entry: Unix time [us], big-endian, then the frame
        if log_file is not None and msg.get_type() != "BAD_DATA":
            log_file.write(int(time.time() * 1e6).to_bytes(8, "big") + msg.get_msgbuf())

    mav.set_send_callback(record)
    state = {"armed": False, "mode": -1, "heartbeat": -math.inf, "yaw": math.nan, "beat": -9.0}
    rows: list[tuple[float, float, float]] = []
    origin: list[float] = []
    start = time.monotonic()

    def now() -> float:
        return time.monotonic() - start

    def beat() -> None:  # a ground station's 1 Hz heartbeat (udpin peers answer to it)
        if now() - state["beat"] >= 1.0:
            mav.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            state["beat"] = now()

    def track(msg, command: float | None = None) -> None:
        record(msg)
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            state.setdefault("system", msg.get_srcSystem())  # the first, as engage() takes
        if msg.get_srcSystem() != state.get("system"):
            return  # another vehicle's, routed to this link
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            state["armed"] = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            state["mode"], state["heartbeat"] = msg.custom_mode, now()
        elif kind == "ATTITUDE":
            state["yaw"] = msg.yaw
        elif kind == "LOCAL_POSITION_NED" and command is not None:
            if not origin:
                origin[:] = [msg.x, msg.y]
            yaw = state["yaw"]
            speed = msg.vx * math.cos(yaw) + msg.vy * math.sin(yaw)
            rows.append((now(), command, speed))
            if math.hypot(msg.x - origin[0], msg.y - origin[1]) > max_distance:
                raise StepTestFault(f"travelled more than --max-distance {max_distance:g} m")
            if abs(speed) > max_speed + 0.5:
                raise StepTestFault(f"speed {speed:.2f} m/s above --max-speed + 0.5")

    def pump(command: float | None = None) -> None:
        beat()
        while (msg := conn.recv_match(blocking=False)) is not None:
            track(msg, command)

    def command_long(command: int, *params: float) -> None:
        values = list(params) + [0.0] * (7 - len(params))
        mav.command_long_send(conn.target_system, conn.target_component, command, 0, *values)

    def setpoint(vx: float) -> None:
        mav.set_position_target_local_ned_send(
            round(1000 * now()),
            conn.target_system,
            conn.target_component,
            mavutil.mavlink.MAV_FRAME_BODY_NED,
            FORWARD_VELOCITY,
            0,
            0,
            0,
            vx,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    armed_here = False
    try:
        if target_system is not None:
            state["system"] = target_system
        try:
            system = engage(
                conn,
                mode=GUIDED,
                arm=arm,
                deadline=deadline,
                target_system=target_system,
                on_message=track,
                log=log,
            )
        except EngageError as exc:
            raise StepTestFault(f"not armed in GUIDED: {exc}") from None
        state["system"] = system
        conn.target_system, conn.target_component = system, 1
        armed_here = arm
        if not state["armed"]:
            raise StepTestFault("the vehicle is disarmed: pass --arm to arm it")
        for message in (mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, 32):  # 32: LOCAL_POSITION_NED
            command_long(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message, 1e6 / rate)
        log(f"armed in GUIDED; steps {steps} m/s, {hold:g} s each")
        profile = [0.0] + [x for step in steps for x in (step, 0.0)]
        period = 1.0 / rate
        first = now()
        for k in range(round(len(profile) * hold * rate)):
            command = profile[int(k * period / hold)]
            setpoint(command)
            while now() < first + (k + 1) * period:
                pump(command)
                if now() - state["heartbeat"] > 2.0:
                    raise StepTestFault("heartbeat lost for 2 s")
                if not state["armed"] or state["mode"] != GUIDED:
                    raise StepTestFault("the vehicle left GUIDED or disarmed")
                time.sleep(0.002)
    except KeyboardInterrupt:
        raise StepTestFault("interrupted (Ctrl-C)") from None
    finally:
        if conn.target_system:
            for _ in range(round(rate)):  # a second of zero set-points, then disarm what we armed
                setpoint(0.0)
                time.sleep(1.0 / rate)
            if armed_here:
                command_long(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        conn.close()
        if log_file is not None:
            log_file.close()
    t, command, speed = zip(*rows, strict=True) if rows else ((), (), ())
    return _finite_rows(t, command, speed, url)


def read_recording(path: str | Path, columns=("t", "cmd_vx", "vx_body"), vehicle=None):
    suffix = Path(path).suffix.lower()
    if suffix == ".tlog":
        return read_tlog(path)
    if suffix == ".bin":
        return read_dataflash(path)
    return read_csv(path, tuple(columns), vehicle=vehicle)


def _vehicle(structure: str, dead_time: float, values: dict) -> VehicleSpec:
    with np.errstate(divide="ignore"):
        limits = {key: 1.0 / np.asarray(values[key], dtype=float) for key in LIMITS}
    values = {
        **values,
        **{key: limit if limit.ndim else float(limit) for key, limit in limits.items()},
    }
    return VehicleSpec(
        dead_time=dead_time,
        max_speed=FREE_SPEED,
        response="first" if structure == "first" else "second",
        stop_at_zero=structure in ("second-stop", "second-coast"),
        **values,
    )


def _fit_structure(
    rec: Recording, structure: str, step: float, max_delay_steps: int, generations: int, seed: int
) -> Fit:
    """Dead time (grid of ``step`` multiples, a shift of the command) and the continuous
    parameters at once: differential evolution over the population, then least squares."""
    from scipy.optimize import differential_evolution, least_squares

    names = {**BOUNDS[structure if structure in BOUNDS else "second"], **LIMITS}
    keys = list(names)
    n = len(rec.t)
    shifted = np.stack(
        [np.concatenate([np.zeros(d), rec.command[: n - d]]) for d in range(max_delay_steps + 1)]
    )

    def speeds(x: np.ndarray) -> np.ndarray:  # x: (1 + len(keys), M) -> (n, M)
        delays = np.rint(x[0]).astype(int)
        values = {k: x[1 + j] for j, k in enumerate(keys)}
        return speed_response(_vehicle(structure, 0.0, values), rec.t, shifted[delays].T)

    grid = np.arange(max_delay_steps + 1)

    def rms_per_delay(x: np.ndarray) -> np.ndarray:  # x: (len(keys), M) -> (delays, M)
        m = x.shape[1]
        every = np.vstack([np.repeat(grid, m), np.tile(x, len(grid))])
        with np.errstate(all="ignore"):  # a candidate too fast for the grid diverges: inf
            error = speeds(every) - rec.speed[:, None]
            rms = np.sqrt(np.mean(error**2, axis=0)).reshape(len(grid), m)
        return np.where(np.isfinite(rms), rms, np.inf)

    def cost(x: np.ndarray) -> np.ndarray:  # the best dead time of the grid for each candidate
        return rms_per_delay(x.reshape(len(keys), -1)).min(axis=0)

    rng = np.random.default_rng(seed)
    low, high = (np.array([names[k][i] for k in keys]) for i in (0, 1))
    population = low + (high - low) * rng.random((8 * len(keys), len(keys)))
    for j, key in enumerate(keys):  # a third of the candidates without each limit
        if key in LIMITS:
            population[rng.random(len(population)) < 1 / 3, j] = 0.0
    found = differential_evolution(
        cost,
        [names[k] for k in keys],
        init=population,
        vectorized=True,
        updating="deferred",
        maxiter=generations,
        seed=seed,
        polish=False,
        tol=1e-7,
    )
    start = np.clip(found.x, low, high)

    def polish(delay: int, start: np.ndarray):
        def columns(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # p and its neighbours
            h = 1e-6 * np.maximum(1.0, np.abs(p))
            h = np.where(p + h > high, -h, h)
            x = np.column_stack([p] + [p + h[j] * np.eye(len(p))[j] for j in range(len(p))])
            return speeds(np.vstack([np.full(x.shape[1], delay), x])), h

        def jacobian(p):
            v, h = columns(p)
            return (v[:, 1:] - v[:, [0]]) / h

        result = least_squares(
            lambda p: columns(p)[0][:, 0] - rec.speed,
            start,
            jac=jacobian,
            bounds=(low, high),
            max_nfev=30,
        )
        return float(np.sqrt(np.mean(result.fun**2))), delay, result.x

    # the grid around the population's dead time, each polished by least squares
    best = int(np.argmin(rms_per_delay(start[:, None])[:, 0]))
    rms, delay, x = min(
        polish(d, start) for d in range(max(0, best - 1), min(best + 1, max_delay_steps) + 1)
    )
    vehicle = _vehicle(structure, delay * step, {k: float(x[j]) for j, k in enumerate(keys)})
    fastest = np.abs(np.diff(rec.command)).max() / step  # a limit above: slews within a step
    for key in LIMITS:
        if getattr(vehicle, key) > fastest:
            vehicle = dataclasses.replace(vehicle, **{key: math.inf})
    return Fit(structure, vehicle, rms, step)


def identify(
    recording: Recording,
    *,
    structures: tuple[str, ...] = STRUCTURES,
    step: float | None = None,
    max_dead_time: float = 0.6,
    generations: int = 60,
    seed: int = 1,
) -> list[Fit]:
    """Fit every structure (module doc); the chosen one first, then by residual."""
    if step is None:
        step = float(np.median(np.diff(recording.t)))
    if not (math.isfinite(step) and step > 0):
        raise ConfigError(f"--step must be > 0, got {step!r}")
    unknown = sorted(set(structures) - set(STRUCTURES))
    if unknown:
        raise ConfigError(f"unknown structure {unknown[0]!r} (allowed: {', '.join(STRUCTURES)})")
    rec = recording.resampled(step)
    delays = max(0, math.floor(max_dead_time / step + 1e-9))
    fits = [_fit_structure(rec, s, step, delays, generations, seed) for s in structures]
    fits.sort(key=lambda fit: fit.rms)
    simplest = min(
        (fit for fit in fits if fit.rms <= SIMPLER * fits[0].rms),
        key=lambda fit: STRUCTURES.index(fit.structure),
    )
    return [simplest] + [fit for fit in fits if fit is not simplest]


def vehicle_yaml(fits: list[Fit], recording: Recording, max_speed: float | None = None) -> str:
    """The ``simulation.vehicle`` section of the best fit, every residual as a comment."""
    import yaml

    best = fits[0]
    lines = [
        f"# Identified by `ppc identify` from {recording.source} ({len(recording.t)} samples, "
        f"{recording.t[-1]:.1f} s, fitted on a {best.step:g} s grid).",
        "# RMS speed error of each structure (m/s):",
    ]
    for fit in fits:
        lines.append(
            f"#   {fit.structure:12s} {fit.rms:.4f}"
            + ("  <- chosen" if fit is best else "")
            + f"  {fit.parameters()}"
        )
    section = best.parameters()
    if max_speed is not None:
        section["max_speed"] = max_speed
    body = yaml.safe_dump({"simulation": {"vehicle": section}}, sort_keys=False)
    return "\n".join(lines) + "\n" + body


def plot_fit(fit: Fit, recording: Recording, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = speed_response(fit.vehicle, recording.t, recording.command)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 6), sharex=True, height_ratios=[3, 1])
    top.plot(recording.t, recording.command, ":", color="grey", label="command")
    top.plot(recording.t, recording.speed, label="measured")
    top.plot(recording.t, model, label=f"model ({fit.structure})")
    top.set_ylabel("speed [m/s]")
    top.legend(loc="best")
    top.set_title(f"{Path(recording.source).name}: RMS {fit.rms:.4f} m/s")
    bottom.plot(recording.t, model - recording.speed)
    bottom.set_ylabel("model - measured")
    bottom.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "log",
        help="CSV (t, command, speed; or a node --csv), MAVLink .tlog, ArduPilot DataFlash .bin, "
        "or 'mavlink'",
    )
    live = parser.add_argument_group("live step test (LOG = mavlink)")
    live.add_argument("--url", help="pymavlink connection, e.g. udpout:127.0.0.1:14550")
    live.add_argument("--arm", action="store_true", help="arm the vehicle (else it must be)")
    live.add_argument("--steps", default="0.5,1.0", help="speed steps [m/s], comma-separated")
    live.add_argument("--hold", type=float, default=5.0, help="s per step and per pause")
    live.add_argument("--step-max-speed", type=float, default=1.0, help="bound [m/s]")
    live.add_argument("--max-distance", type=float, default=20.0, help="bound [m]")
    live.add_argument("--record", type=Path, help="write the step test's t,cmd_vx,vx_body CSV")
    live.add_argument("--tlog", type=Path, help="write every frame both ways as a .tlog")
    live.add_argument(
        "--target-system", type=int, help="the autopilot's system id (default: the first seen)"
    )
    live.add_argument(
        "--deadline", type=float, default=120.0, help="s to get GUIDED (and arming) to hold"
    )
    parser.add_argument(
        "--columns", default="t,cmd_vx,vx_body", help="CSV columns: time,command,speed"
    )
    parser.add_argument("--vehicle", type=int, help="the follower of a node run file (u{i}, v{i})")
    parser.add_argument(
        "--structures", default=",".join(STRUCTURES), help="models to fit, comma-separated"
    )
    parser.add_argument("--step", type=float, help="resampling grid [s] (default: median period)")
    parser.add_argument("--max-dead-time", type=float, default=0.6, help="[s]")
    parser.add_argument("--generations", type=int, default=60, help="differential evolution")
    parser.add_argument("--max-speed", type=float, help="add max_speed [m/s] to the section")
    parser.add_argument("--out", type=Path, help="write the YAML here (default: stdout)")
    parser.add_argument("--plot", type=Path, help="PNG of measured vs model (default: beside LOG)")


def run(args: argparse.Namespace) -> int:
    columns = tuple(name.strip() for name in args.columns.split(","))
    if len(columns) != 3:
        raise ConfigError(f"--columns: expected time,command,speed, got {args.columns!r}")
    if args.log == "mavlink":
        if not args.url:
            raise ConfigError("identify mavlink needs --url")
        try:
            recording = step_test(
                args.url,
                steps=tuple(float(x) for x in args.steps.split(",")),
                hold=args.hold,
                arm=args.arm,
                max_speed=args.step_max_speed,
                max_distance=args.max_distance,
                deadline=args.deadline,
                target_system=args.target_system,
                tlog=args.tlog,
            )
        except StepTestFault as exc:
            print(f"step test stopped: {exc}")
            return 1
        if args.record:
            np.savetxt(
                args.record,
                np.column_stack([recording.t, recording.command, recording.speed]),
                delimiter=",",
                header="t,cmd_vx,vx_body",
                comments="",
            )
    else:
        recording = read_recording(args.log, columns, args.vehicle)
    fits = identify(
        recording,
        structures=tuple(s.strip() for s in args.structures.split(",")),
        step=args.step,
        max_dead_time=args.max_dead_time,
        generations=args.generations,
    )
    text = vehicle_yaml(fits, recording, args.max_speed)
    if args.out:
        args.out.write_text(text)
        print(f"wrote {args.out}")
    else:
        print(text, end="")
    plot = args.plot or Path(
        "mavlink-step-test.png"
        if args.log == "mavlink"
        else Path(args.log).with_suffix(".identified.png")
    )
    print(f"plot {plot_fit(fits[0], recording, plot)}")
    return 0
