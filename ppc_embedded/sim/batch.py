"""All N controllers of a platoon at once: the stages of :mod:`ppc_embedded.stages` vectorised.

:class:`BatchController` composes the ``...Array`` twin of each stage of
:class:`~ppc_embedded.VehicleController` in the same order (tests/test_stages.py holds every
pair equal, stage by stage; tests/test_sim.py whole trajectories), for inputs that are always
valid: the simulator feeds it when its sensors cannot drop samples (no input guard, no safe
command); with sensors that can, it uses the per-vehicle controllers.
"""

from __future__ import annotations

import numpy as np

from ppc_embedded.config import PlatoonConfig
from ppc_embedded.law import spacing_error
from ppc_embedded.stages.degraded import RESTART
from ppc_embedded.stages.funnels import PositionFunnelStageArray, VelocityFunnelStageArray
from ppc_embedded.stages.limiter import OutputLimiterArray
from ppc_embedded.stages.v2v import V2VEstimateArray
from ppc_embedded.status import FUNNEL, V2V_LOST

__all__ = ["BatchController"]


class BatchController:
    """Vectorised controllers 1..N of ``config``; ``step(t, front, rear, speed) -> outputs``.

    ``rate_limit=False`` drops the config's rate limit (continuous time has no sample period).
    """

    def __init__(self, config: PlatoonConfig, rate_limit: bool = True) -> None:
        n = config.vehicles
        self.n = n
        self.config = config
        self.kinematic = config.mode == "kinematic"
        self.desired = np.array([f.desired_gap for f in config.funnels])
        self.kp = np.array(config.kp)
        self.headway = config.headway  # s; PF, dynamic mode only (config enforces it)
        clamp = config.guards.funnel_clamp
        self.front = PositionFunnelStageArray(np, list(config.funnels), clamp)
        # BD: vehicle i < N subtracts follower i+1's term (row i of S^T), with i+1's funnel,
        # i.e. follower i+1's front stage evaluated on i's rear gap; vehicle N has none
        self.bidirectional = config.architecture == "bd" and n > 1
        self.rear = PositionFunnelStageArray(np, list(config.funnels), clamp)
        self.velocity = VelocityFunnelStageArray(
            np,
            config.velocity_funnel,
            clamp,
            np.array(config.kv),
            n,
            config.ki,
            config.integral_limit,
        )
        rate = config.rate_limit if rate_limit else None
        self.limiter = OutputLimiterArray(np, config.output_limit, rate, n)
        co = config.cooperation
        self.cooperation = co
        rho_inf = np.array([f.rho_inf for f in config.funnels])
        self.v2v = (
            None if co is None else V2VEstimateArray(np, co, config.guards.max_speed, rho_inf, n)
        )
        self.reset()

    def reset(self) -> None:
        for stage in (
            self.front,
            self.rear,
            self.velocity,
            self.limiter,
            self.v2v,
        ):
            if stage is not None:
                stage.reset()
        n = self.n
        self.last_t = -np.inf
        self.t0 = np.zeros(n)  # when each vehicle's funnels (re)started
        self.v_d = np.zeros(n)
        self.flags = np.zeros(n, dtype=np.int64)
        self.distance_error = np.zeros(n)  # what each vehicle broadcasts

    def cooperate(self, stamp, *values, **named) -> None:
        """``VehicleController.cooperate`` for all N at once (scalars broadcast to (N,))."""
        self.v2v.receive(stamp, *values, **named)

    def forget_v2v_stamps(self) -> None:
        """Accept the next messages whatever their stamps (a continuous-time solver's stages
        may go back in time)."""
        self.v2v.leader_stamp[:] = self.v2v.predecessor_stamp[:] = -np.inf

    @property
    def output(self) -> np.ndarray:
        return self.limiter.previous

    @property
    def e_p(self) -> np.ndarray:
        return self.front.e

    @property
    def rho_p(self) -> np.ndarray:
        return self.front.rho

    @property
    def e_v(self) -> np.ndarray:
        return self.velocity.e

    @property
    def rho_v(self) -> np.ndarray:
        return self.velocity.rho

    def step(
        self, t: float, front_gaps: np.ndarray, rear_gaps: np.ndarray | None, speeds: np.ndarray
    ) -> np.ndarray:
        """Outputs of all N controllers at time ``t`` (seconds since engagement).

        ``front_gaps[i-1]`` = p_{i-1} - p_i; ``rear_gaps[i-1]`` = p_i - p_{i+1} (ignored for the
        last vehicle and under PF). ``rear_gaps=None`` means each rear gap equals the follower's
        front gap (one ideal sensor per gap), so follower i+1's front term is reused.
        """
        dt = t - self.last_t
        self.last_t = t
        # 2. the spacing error, the V2V estimate and the degraded mode
        e_p = spacing_error(front_gaps, self.desired, self.headway, speeds)
        v2v = self.v2v
        lost = wide = None
        if v2v is not None:
            lost = v2v.update(t, dt, front_gaps, speeds, e_p)
            if self.cooperation.needs_distance:
                self.distance_error = v2v.distance_error
            wide = v2v.degraded
            if wide is not None:  # the nominal funnels re-engage
                self.t0 = np.where(v2v.switch & RESTART, t, self.t0)
            e_p = v2v.funnel_error
        tau = t - self.t0
        # 3. the position funnel(s) -> v_d
        term = self.front.term(self.front.rho_at(tau, wide), e_p)
        violated = self.front.hit
        if self.bidirectional:
            if rear_gaps is None and wide is None:  # the follower's front term itself
                rear_term, rear_hit = term, violated
            else:
                rear = front_gaps if rear_gaps is None else _shift_in(rear_gaps)
                own_tau = _shift_in(np.broadcast_to(tau, (self.n,)))
                rear_term = self.rear.term(self.rear.rho_at(own_tau), rear - self.desired)
                rear_hit = self.rear.hit
                if wide is not None:  # degraded: PF, the gap ahead alone
                    own_wide = _shift_in(wide)
                    rear_term = np.where(own_wide, 0.0, rear_term)
                    rear_hit = rear_hit & ~own_wide
            # in place: both are fresh arrays (numpy buffers the overlap of term with itself)
            term[:-1] -= rear_term[1:]
            violated = violated.copy()
            violated[:-1] |= rear_hit[1:]
        v_d = self.kp * term if v2v is None else v2v.desired_speed(term, self.kp, self.v_d)
        self.v_d = output = v_d
        # 4. the velocity loop -> u, with the integral action
        if not self.kinematic:
            output = self.velocity.force(tau, speeds - v_d, dt)
            violated = violated | self.velocity.hit
        if v2v is not None:
            output = output + v2v.a_ff
        # 5. the output limits
        output = self.limiter.apply(output, dt)
        self.flags = violated * FUNNEL | self.limiter.flags
        if lost is not None:
            self.flags |= lost * V2V_LOST
        return output


def _shift_in(rear_gaps: np.ndarray) -> np.ndarray:
    """Vehicle i's rear gap placed at index i (follower i+1's slot) so i+1's funnel applies."""
    shifted = np.empty_like(rear_gaps)
    shifted[1:] = rear_gaps[:-1]
    shifted[0] = 0.0  # unused: follower 1 is nobody's follower
    return shifted
