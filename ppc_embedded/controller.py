"""One follower's PPC controller: the law of :mod:`ppc_embedded.law` in the stages of
:mod:`ppc_embedded.stages`, composed top to bottom by :meth:`VehicleController.step`.

A tick: the input guard (each input validated, held, timed out), the safe command until all
inputs are valid, the spacing error, the V2V estimate and the degraded mode (with a
``cooperative:`` section), the position funnel(s) giving v_d, the velocity funnel giving u
(dynamic mode) with the integral action, the acceleration feed-forward, the output limiter.
Each stage keeps its last terms; the controller's attributes read them. ``step`` builds no
containers (``__slots__`` everywhere; tests check the bytecode and tracemalloc). The reasons
behind each stage, and its measurements: ``docs/controller.md``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from ppc_embedded.law import funnel_margin, modulated_error, performance, spacing_error
from ppc_embedded.parameters import (
    ARCHITECTURES,
    FALLBACKS,
    MODES,
    Cooperation,
    Funnel,
    VelocityFunnel,
    finite_positive,
    require,
)
from ppc_embedded.stages.degraded import RESTART
from ppc_embedded.stages.funnels import PositionFunnelStage, VelocityFunnelStage
from ppc_embedded.stages.inputs import HeldInput
from ppc_embedded.stages.limiter import OutputLimiter
from ppc_embedded.stages.v2v import ODOMETRY_TICKS, V2VEstimate
from ppc_embedded.status import FRONT_BAD, HELD, NOT_ENGAGED, REAR_BAD, SPEED_BAD, TIMEOUT, Status

__all__ = [
    "ARCHITECTURES",
    "FALLBACKS",
    "MODES",
    "ODOMETRY_TICKS",
    "Cooperation",
    "Funnel",
    "Status",
    "VehicleController",
    "VelocityFunnel",
]

_INF = math.inf


class VehicleController:
    """PPC for follower i: ``step(t, front_gap, rear_gap, speed)`` returns u [N] or v_d [m/s].

    ``architecture`` ``"pf"`` (eq. v_d_predecessor_f) or ``"bd"`` (eq. v_d_bidirectional, with
    ``rear`` the follower's funnel, ``None`` for the last vehicle); ``mode`` ``"dynamic"``
    (returns the force u of eq. u) or ``"kinematic"`` (returns v_d, as in the paper's robot
    experiment). Limits, guards, the injectable ``clock`` (for ``__call__``), ``cooperation``
    (:class:`~ppc_embedded.parameters.Cooperation`, fed by :meth:`cooperate`) and integral
    action ``ki`` [N/m] clamped to ``integral_limit`` (dynamic mode, not in the paper) are
    constructor arguments, as in simple-pid.

    After each step the tick's terms are readable: ``e_p``, ``rho_p``, ``xi_p``, ``eps_p``
    (front funnel), ``e_rear``, ``rho_rear``, ``xi_rear`` (BD), ``v_d``, ``e_v``, ``rho_v``,
    ``xi_v``, ``eps_v``, ``output``, ``flags`` / ``status`` (:class:`Status`), the margins
    (``position_margin``, ``rear_margin``, ``velocity_margin``, ``funnel_margin``), ``v_ff``
    and ``a_ff`` (feed-forward), ``v2v_rejected``, ``integral`` and ``distance_error`` (what
    to broadcast: NaN when there is nothing to send).
    """

    __slots__ = (
        "architecture",
        "mode",
        "front",
        "rear",
        "velocity_funnel",
        "kp",
        "kv",
        "output_limit",
        "rate_limit",
        "input_timeout",
        "safe_command",
        "max_range",
        "max_speed",
        "funnel_clamp",
        "clock",
        "cooperation",
        "ki",
        "integral_limit",
        # the stages
        "_front_gap",
        "_rear_gap",
        "_speed",
        "_front_funnel",
        "_rear_funnel",
        "_velocity_funnel",
        "_v2v",
        "_limiter",
        # constants of the hot path
        "_front_desired",
        "_front_headway",
        "_rear_desired",
        "_kinematic",
        "_reads_speed",
        "_rear_shares_rho",
        # state
        "_engaged",
        "_t0",
        "_clock_t0",
        "_last_t",
        # this tick
        "v_d",
        "flags",
    )

    def __init__(
        self,
        front: Funnel,
        *,
        kp: float,
        kv: float = 1.0,
        architecture: str = "pf",
        mode: str = "dynamic",
        rear: Funnel | None = None,
        velocity_funnel: VelocityFunnel | None = None,
        output_limit: float = math.inf,
        rate_limit: float | None = None,
        input_timeout: float = 0.1,
        safe_command: float = 0.0,
        max_range: float = 1.0e3,
        max_speed: float = 100.0,
        funnel_clamp: float = 1.0e-3,
        clock: Callable[[], float] = time.monotonic,
        cooperation: Cooperation | None = None,
        ki: float = 0.0,
        integral_limit: float = math.inf,
    ) -> None:
        require(architecture in ARCHITECTURES, f"architecture must be one of {ARCHITECTURES}")
        require(mode in MODES, f"mode must be one of {MODES}, got {mode!r}")
        require(rear is None or architecture == "bd", "rear funnel given but architecture is 'pf'")
        finite_positive("kp", kp)
        finite_positive("kv", kv)
        require(output_limit > 0.0, f"output_limit must be > 0, got {output_limit!r}")
        require(
            rate_limit is None or (math.isfinite(rate_limit) and rate_limit > 0.0),
            f"rate_limit must be None or finite and > 0, got {rate_limit!r}",
        )
        require(
            math.isfinite(input_timeout) and input_timeout >= 0.0,
            f"input_timeout must be finite and >= 0, got {input_timeout!r}",
        )
        require(
            math.isfinite(safe_command) and abs(safe_command) <= output_limit,
            f"safe_command must be finite and within +-output_limit, got {safe_command!r}",
        )
        require(
            math.isfinite(ki) and ki >= 0.0 and (ki == 0.0 or mode == "dynamic"),
            f"ki must be finite and >= 0, and 0 in kinematic mode; got {ki!r}",
        )
        require(integral_limit > 0.0, f"integral_limit must be > 0, got {integral_limit!r}")
        finite_positive("max_range", max_range)
        finite_positive("max_speed", max_speed)
        require(0.0 < funnel_clamp < 1.0, f"funnel_clamp must be in (0, 1), got {funnel_clamp!r}")
        require(
            front.headway == 0.0 or (architecture == "pf" and mode == "dynamic"),
            "a time headway needs architecture 'pf' and mode 'dynamic' (the own speed input; "
            "BD's rear term would need the follower's speed)",
        )
        require(
            cooperation is None
            or not cooperation.needs_distance
            or (architecture == "pf" and front.headway == 0.0),
            "cooperation.leader_distance_weight needs architecture 'pf' and no headway",
        )
        self.architecture = architecture
        self.mode = mode
        self.front = front
        self.rear = rear
        self.velocity_funnel = velocity_funnel or VelocityFunnel()
        self.kp = float(kp)
        self.kv = float(kv)
        self.output_limit = float(output_limit)
        self.rate_limit = rate_limit
        self.input_timeout = float(input_timeout)
        self.safe_command = float(safe_command)
        self.max_range = float(max_range)
        self.max_speed = float(max_speed)
        self.funnel_clamp = float(funnel_clamp)
        self.clock = clock
        self.cooperation = cooperation
        self.ki = float(ki)
        self.integral_limit = float(integral_limit)
        timeout = self.input_timeout
        self._front_gap = HeldInput(0.0, self.max_range, timeout, FRONT_BAD)
        self._rear_gap = HeldInput(0.0, self.max_range, timeout, REAR_BAD)
        self._speed = HeldInput(-self.max_speed, self.max_speed, timeout, SPEED_BAD)
        self._front_funnel = PositionFunnelStage(front, self.funnel_clamp)
        self._rear_funnel = None if rear is None else PositionFunnelStage(rear, self.funnel_clamp)
        self._velocity_funnel = VelocityFunnelStage(
            self.velocity_funnel, self.funnel_clamp, self.kv, self.ki, self.integral_limit
        )
        self._v2v = (
            None if cooperation is None else V2VEstimate(cooperation, self.max_speed, front.rho_inf)
        )
        self._limiter = OutputLimiter(self.output_limit, rate_limit)
        self._front_desired = front.desired_gap
        self._front_headway = front.headway
        self._rear_desired = rear.desired_gap if rear is not None else 0.0
        self._rear_shares_rho = rear is not None and self._rear_funnel.shares_rho(
            self._front_funnel
        )
        self._kinematic = mode == "kinematic"
        # kinematic mode's speed input is optional: read where the cooperation needs it (the
        # distance relay's odometry, the range-rate fallback)
        self._reads_speed = not self._kinematic or (
            cooperation is not None
            and (cooperation.needs_distance or cooperation.fallback == "range_rate")
        )
        self.reset()

    def reset(self) -> None:
        """Forget all state: the next valid tick engages again and latches ``rho_v`` anew."""
        self._engaged = False
        self._t0 = 0.0
        self._clock_t0 = math.nan
        self._last_t = -math.inf
        for stage in (
            self._front_gap,
            self._rear_gap,
            self._speed,
            self._front_funnel,
            self._rear_funnel,
            self._velocity_funnel,
            self._v2v,
            self._limiter,
        ):
            if stage is not None:
                stage.reset()
        self.v_d = 0.0
        self.flags = int(Status.NOT_ENGAGED)

    @property
    def engaged(self) -> bool:
        """True once a tick with all inputs valid has latched the funnels."""
        return self._engaged

    @property
    def status(self) -> Status:
        """The last tick's flags as a :class:`Status`."""
        return Status(self.flags)

    def __call__(self, front_gap: float, rear_gap: float | None, speed: float | None) -> float:
        """``step`` with ``t`` read from the injected ``clock``, counted from the first call."""
        now = self.clock()
        if self._clock_t0 != self._clock_t0:
            self._clock_t0 = now
        return self.step(now - self._clock_t0, front_gap, rear_gap, speed)

    def cooperate(
        self,
        stamp: float,
        leader_speed: float = math.nan,
        leader_accel: float = math.nan,
        predecessor_speed: float = math.nan,
        predecessor_accel: float = math.nan,
        predecessor_distance: float = math.nan,
    ) -> None:
        """Store V2V information valid at ``stamp`` (the sender's time, same base as ``step``).

        Speeds [m/s], accelerations [m/s^2], the predecessor's distance error to the leader [m];
        NaN = not in this message (what is stored is kept). A speed is taken when finite with
        ``|v| <= max_speed``, its stamp finite and not older than the stored one (late messages
        do not overwrite newer ones); its acceleration rides along when finite with ``|a| <=
        max_accel``, else counts 0; a distance error when finite and not older. Information
        stamped more than the timeout ahead of ``step``'s t is discarded there (clock skew). A
        call that stores nothing while giving a value, or with a non-finite stamp, counts in
        ``v2v_rejected``. Without ``cooperation`` nothing is stored.
        """
        if self._v2v is not None:
            self._v2v.receive(
                stamp,
                leader_speed,
                leader_accel,
                predecessor_speed,
                predecessor_accel,
                predecessor_distance,
            )

    def step(
        self, t: float, front_gap: float, rear_gap: float | None, speed: float | None
    ) -> float:
        """One control tick; returns the force u [N] (dynamic) or v_d [m/s] (kinematic).

        ``t``: seconds since engagement, non-decreasing; ``front_gap`` = p_{i-1} - p_i;
        ``rear_gap`` = p_i - p_{i+1} (BD only, else ignored); ``speed`` = v_i (dynamic mode;
        kinematic mode reads it only where the cooperation needs it).
        """
        if not self._last_t <= t < _INF:
            raise ValueError(f"t must be finite and non-decreasing: {t!r} after {self._last_t!r}")
        dt = t - self._last_t
        self._last_t = t
        # 1. the input guard: validated, held, timed out; until all are valid, the safe command
        flags = front_flags = self._front_gap.take(t, front_gap)
        front_gap = self._front_gap.value
        if self._rear_funnel is not None:
            flags |= self._rear_gap.take(t, rear_gap)
            rear_gap = self._rear_gap.value
        speed_flags = self._speed.take(t, speed) if self._reads_speed else 0
        speed = self._speed.value
        if not self._kinematic:  # the velocity funnel's input (kinematic mode: optional)
            flags |= speed_flags
        if flags and (flags & TIMEOUT or not self._engaged):
            return self._safe_command(dt, flags)
        if not self._engaged:
            self._engaged = True
            self._t0 = t
        # 2. the spacing error, the V2V estimate and the degraded mode (fallback hold)
        if self._front_headway:  # constant time headway: d_0 + h v, v measured this tick
            e_p = spacing_error(front_gap, self._front_desired, self._front_headway, speed)
        else:
            e_p = front_gap - self._front_desired
        v2v = self._v2v
        degraded = False
        if v2v is not None:
            flags |= v2v.update(t, dt, front_gap, not front_flags, speed, speed_flags, e_p)
            if v2v.switch & RESTART:  # the nominal funnels re-engage
                self._t0 = t
            degraded = v2v.degraded
            e_p = v2v.funnel_error  # with the relayed distance error, unless degraded
        tau = t - self._t0
        # 3. the position funnel(s) -> v_d, eqs. (v_d_predecessor_f), (v_d_bidirectional)
        front = self._front_funnel
        # eq. (performance_functions), once for the funnels that share it; degraded: the band
        rho = 1.0 if degraded else performance(tau, 1.0, front.floor, front.decay)
        v_d = front.term(rho, e_p)
        flags |= front.hit
        rear = self._rear_funnel
        if rear is not None and not degraded:  # degraded: the gap ahead alone
            if not self._rear_shares_rho:
                rho = performance(tau, 1.0, rear.floor, rear.decay)
            v_d -= rear.term(rho, rear_gap - self._rear_desired)
            flags |= rear.hit
        v_d = v_d * self.kp if v2v is None else v2v.desired_speed(v_d, self.kp, self.v_d)
        self.v_d = output = v_d
        # 4. the velocity loop -> u, eq. (u), with the integral action
        if not self._kinematic:
            output = self._velocity_funnel.force(tau, speed - v_d, dt)
            flags |= self._velocity_funnel.hit
        if v2v is not None:
            output += v2v.a_ff
        # 5. the output limits
        output = self._limiter.apply(output, dt, False)
        self.flags = flags | self._limiter.flags
        return output

    def _safe_command(self, dt: float, flags: int) -> float:
        """An input timed out, or not every input has been valid yet: ``safe_command``."""
        if self._v2v is not None:
            self._v2v.distance_error = math.nan  # nothing to broadcast: the followers fall back
        output = self._limiter.apply(self.safe_command, dt, True)  # at once: no rate limit
        flags = (flags & ~HELD) | (0 if self._engaged else NOT_ENGAGED)
        self.flags = flags | self._limiter.flags
        return output

    # --- introspection: the stages' last terms (read, nothing stored per tick) ----------------
    @property
    def output(self) -> float:
        """The last tick's output (u or v_d after the limits, or the safe command)."""
        return self._limiter.previous

    @property
    def e_p(self) -> float:
        """The front funnel's error of the last tick (with the relayed distance error)."""
        return self._front_funnel.e

    @property
    def rho_p(self) -> float:
        return self._front_funnel.rho

    @property
    def xi_p(self) -> float:
        return self._front_funnel.xi

    @property
    def e_rear(self) -> float:
        return 0.0 if self._rear_funnel is None else self._rear_funnel.e

    @property
    def rho_rear(self) -> float:
        return 1.0 if self._rear_funnel is None else self._rear_funnel.rho

    @property
    def xi_rear(self) -> float:
        return 0.0 if self._rear_funnel is None else self._rear_funnel.xi

    @property
    def e_v(self) -> float:
        return self._velocity_funnel.e

    @property
    def rho_v(self) -> float:
        return self._velocity_funnel.rho

    @property
    def xi_v(self) -> float:
        return self._velocity_funnel.xi

    @property
    def v_ff(self) -> float:
        """The speed feed-forward in v_d (0 without cooperation)."""
        return 0.0 if self._v2v is None else self._v2v.v_ff

    @property
    def a_ff(self) -> float:
        """The acceleration feed-forward added to the output (0 without cooperation)."""
        return 0.0 if self._v2v is None else self._v2v.a_ff

    @property
    def v2v_rejected(self) -> int:
        """Count of :meth:`cooperate` calls that stored nothing they gave."""
        return 0 if self._v2v is None else self._v2v.rejected

    @property
    def integral(self) -> float:
        """The integral action's force [N] (0 with ``ki`` = 0)."""
        return self._velocity_funnel.integral

    @property
    def degraded(self) -> bool:
        """The degraded mode (fallback hold) is on: the wide funnel."""
        return self._v2v is not None and self._v2v.degraded

    @property
    def distance_error(self) -> float:
        """The vehicle's distance error to the leader, to broadcast (the relay); NaN when there
        is nothing to send: before a step computed it, after a safe-command tick, without the
        relay."""
        return math.nan if self._v2v is None else self._v2v.distance_error

    @property
    def eps_p(self) -> float:
        """Modulated position error of the last tick, eq. (epsilon_p)."""
        return modulated_error(self.xi_p, self.front.m_lower, self.front.m_upper)

    @property
    def eps_v(self) -> float:
        """Modulated velocity error of the last tick, eq. (epsilon_v)."""
        return modulated_error(self.xi_v, 1.0, 1.0)

    @property
    def position_margin(self) -> float:
        """Funnel margin of the front gap (1 centred, 0 on an edge, < 0 outside), unclamped."""
        return funnel_margin(self.e_p / self.rho_p, self.front.m_lower, self.front.m_upper)

    @property
    def rear_margin(self) -> float:
        """Funnel margin of the follower's gap (BD); 1.0 when there is no rear term."""
        if self.rear is None:
            return 1.0
        return funnel_margin(self.e_rear / self.rho_rear, self.rear.m_lower, self.rear.m_upper)

    @property
    def velocity_margin(self) -> float:
        """Funnel margin of the velocity error (dynamic mode); 1.0 in kinematic mode."""
        if self._kinematic:
            return 1.0
        return funnel_margin(self.e_v / self.rho_v, 1.0, 1.0)

    @property
    def funnel_margin(self) -> float:
        """The smallest of the three margins: how close the last tick came to any funnel edge."""
        return min(self.position_margin, self.rear_margin, self.velocity_margin)
