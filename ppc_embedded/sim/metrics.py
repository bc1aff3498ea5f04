"""Run metrics, computed on every tick in chunks: what a run guarantees per vehicle, the
paper's E_ts, E_ss (eqs. metric, metric2) and string stability.

String stability (Swaroop and Hedrick 1996; Ploeg et al. 2014, "Lp string stability"): a
disturbance must not grow as it travels down the string. Measured here, after the transient
(t >= t_s), on the spacing errors ``e_i = p_{i-1} - p_i - Delta_i(t)``:

* ``peak_error[i] = ||e_i||_inf`` and ``amplification_inf = max_i ||e_i||_inf / ||e_1||_inf``,
* ``amplification_l2``: the same with ``||e_i||_2 = sqrt(integral e_i^2 dt)``,
* ``string_stable``: ``amplification_inf <= 1 + STRING_TOLERANCE``.

The ratio is >= 1 by construction (i = 1 is in the max). The tolerance absorbs the spread that
heterogeneous vehicles with their own disturbances give a string that does not amplify;
a string-unstable platoon grows its errors geometrically and leaves it far behind.
``Delta_i(t) = Delta_i + headway v_i(t)`` for a constant time-headway policy (``headway = 0``:
the paper's constant spacing). The funnel margins use the config's own spacing
(``platoon.headway``, :func:`~ppc_embedded.law.spacing_error`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ppc_embedded.config import PlatoonConfig
from ppc_embedded.controller import Status
from ppc_embedded.law import funnel_margin, performance, spacing_error
from ppc_embedded.sim.models import uniform_or_array

__all__ = ["STRING_TOLERANCE", "Metrics", "Tracker", "string_amplification"]

STRING_TOLERANCE = 0.1

FUNNEL = int(Status.FUNNEL_VIOLATION)
SATURATED = int(Status.SATURATED)


@dataclass
class Metrics:
    """What a run guarantees, per vehicle (index 0 = follower 1), and the paper's E_ts, E_ss."""

    funnel_held: np.ndarray  # bool: position funnel (true gap) and velocity funnel never left
    position_margin: np.ndarray  # smallest funnel_margin of the true gap (< 0: left the funnel)
    first_violation: np.ndarray  # s, NaN if never (position or velocity funnel)
    min_gap: np.ndarray
    max_gap: np.ndarray
    max_abs_output: np.ndarray
    max_output_time: np.ndarray
    flags: np.ndarray  # OR of every tick's status flags
    saturated_fraction: np.ndarray  # share of ticks with the output at its limit
    e_ts: float  # eq. (metric)
    e_ss: float  # eq. (metric2)
    t_s: float
    peak_error: np.ndarray  # ||e_i||_inf over t >= t_s (NaN: no tick after t_s)
    amplification_inf: float  # max_i ||e_i||_inf / ||e_1||_inf (>= 1; NaN: no tick after t_s)
    amplification_l2: float  # max_i ||e_i||_2 / ||e_1||_2
    string_stable: bool  # amplification_inf <= 1 + STRING_TOLERANCE

    @property
    def peak_output(self) -> np.ndarray:
        """Peak abs(u_i) per follower (api name; the same array as ``max_abs_output``)."""
        return self.max_abs_output

    def as_dict(self) -> dict:
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()
        }


class Tracker:
    """Extremes and integrals over every tick, fed in chunks of ticks (vectorised per chunk)."""

    def __init__(
        self,
        config: PlatoonConfig,
        t_s: float,
        t_end: float = math.inf,
        headway: float | None = None,
        engaged_at: np.ndarray | None = None,
    ) -> None:
        """``headway``: the spacing policy of the string-stability errors (None: the config's
        ``platoon.headway``, which the funnel margins always use); ``engaged_at``: per follower,
        the time its controller engaged (its funnel's t = 0; default 0 for all); earlier samples
        are outside any funnel and not judged by it."""
        f = config.funnels
        n = config.vehicles
        # one float where all followers share a parameter: the funnels of a chunk then cost one
        # exp per tick, not per tick and follower
        self.desired = uniform_or_array([x.desired_gap for x in f])
        self.offsets = np.cumsum([x.desired_gap for x in f])  # Delta_{0,i}
        self.m_lower = uniform_or_array([x.m_lower for x in f])
        self.m_upper = uniform_or_array([x.m_upper for x in f])
        self.floor = uniform_or_array([x.floor for x in f])
        self.decay = uniform_or_array([x.decay for x in f])
        self.t_s = t_s
        self.t_end = t_end  # E_ss integrates over [t_s, t_end): the sample at T closes it
        self.margin = np.full(n, np.inf)
        self.first_violation = np.full(n, np.nan)
        self.min_gap = np.full(n, np.inf)
        self.max_gap = np.full(n, -np.inf)
        self.max_out = np.zeros(n)
        self.max_out_t = np.zeros(n)
        self.flags = np.zeros(n, dtype=np.int64)
        self.saturated_ticks = np.zeros(n)
        self.ticks = 0
        self.e_ts = 0.0
        self.e_ss = 0.0
        self.n = n
        self.funnel_headway = config.headway
        self.headway = config.headway if headway is None else headway
        self.peak_error = np.zeros(n)
        self.square_error = np.zeros(n)  # integral of e_i^2 over t >= t_s
        self.settled_ticks = 0
        self.engaged_at = uniform_or_array(np.zeros(n) if engaged_at is None else engaged_at)

    def update(self, t, dt: float, p, v, output, flags) -> None:
        """Fold in ticks at times ``t`` (K,) with states p, v (K, N+1), output, flags (K, N)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        p, v = np.atleast_2d(p), np.atleast_2d(v)
        output, flags = np.atleast_2d(output), np.atleast_2d(flags)
        gaps = p[:, :-1] - p[:, 1:]
        since = t[:, None] - self.engaged_at
        rho = performance(np.maximum(since, 0.0), 1.0, self.floor, self.decay, xp=np)
        e_p = spacing_error(gaps, self.desired, self.funnel_headway, v[:, 1:])
        margin = funnel_margin(e_p / rho, self.m_lower, self.m_upper, xp=np)
        before = since < 0.0
        if before.any():
            margin[np.broadcast_to(before, margin.shape)] = np.inf
        np.minimum(self.margin, margin.min(axis=0), out=self.margin)
        violated = (margin <= 0.0) | ((flags & FUNNEL) != 0)
        new = violated.any(axis=0) & np.isnan(self.first_violation)
        if new.any():
            self.first_violation[new] = t[violated[:, new].argmax(axis=0)]
        np.minimum(self.min_gap, gaps.min(axis=0), out=self.min_gap)
        np.maximum(self.max_gap, gaps.max(axis=0), out=self.max_gap)
        magnitude = np.abs(output)
        at = magnitude.argmax(axis=0)
        peak = magnitude[at, np.arange(self.n)]
        bigger = peak > self.max_out
        self.max_out[bigger] = peak[bigger]
        self.max_out_t[bigger] = t[at[bigger]]
        self.flags |= np.bitwise_or.reduce(flags, axis=0)
        self.saturated_ticks += ((flags & SATURATED) != 0).sum(axis=0)
        self.ticks += len(t)
        transient = t < self.t_s
        # the string errors: against the funnels' spacing unless another policy was asked for
        same = self.headway == self.funnel_headway
        e = e_p if same else spacing_error(gaps, self.desired, self.headway, v[:, 1:])
        if self.headway:
            offsets = np.cumsum(self.desired + self.headway * v[:, 1:], axis=1)
        else:
            offsets = self.offsets
        settled = e[~transient]
        if len(settled):
            np.maximum(self.peak_error, np.abs(settled).max(axis=0), out=self.peak_error)
            self.square_error += (settled * settled).sum(axis=0) * dt
            self.settled_ticks += len(settled)
        e = p[:, :1] - p[:, 1:] - offsets  # e_{p0,i}
        de = v[:, :1] - v[:, 1:]
        energy = ((e * e).sum(axis=1) + (de * de).sum(axis=1)) * (dt / self.n)
        self.e_ts += float(energy[transient].sum())
        self.e_ss += float(energy[~transient & (t < self.t_end - 1e-9)].sum())

    def metrics(self) -> Metrics:
        if self.settled_ticks:
            peak = self.peak_error.copy()
            amplification_inf = string_amplification(peak)
            amplification_l2 = string_amplification(np.sqrt(self.square_error))
        else:
            peak = np.full(self.n, np.nan)
            amplification_inf = amplification_l2 = math.nan
        return Metrics(
            funnel_held=np.isnan(self.first_violation),
            position_margin=self.margin,
            first_violation=self.first_violation,
            min_gap=self.min_gap,
            max_gap=self.max_gap,
            max_abs_output=self.max_out,
            max_output_time=self.max_out_t,
            flags=self.flags,
            saturated_fraction=self.saturated_ticks / max(1, self.ticks),
            e_ts=self.e_ts,
            e_ss=self.e_ss,
            t_s=self.t_s,
            peak_error=peak,
            amplification_inf=amplification_inf,
            amplification_l2=amplification_l2,
            string_stable=bool(amplification_inf <= 1.0 + STRING_TOLERANCE),
        )


def string_amplification(norms: np.ndarray) -> float:
    """``max_i norms[i] / norms[0]``: 1 if no follower's error exceeds follower 1's; inf when
    follower 1 has no error and another has."""
    first, worst = float(norms[0]), float(np.max(norms))
    if first > 0.0:
        return worst / first
    return 1.0 if worst == 0.0 else math.inf
