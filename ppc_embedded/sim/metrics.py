"""Run metrics, computed on every tick in chunks: what a run guarantees per vehicle, and the
paper's E_ts, E_ss (eqs. metric, metric2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ppc_embedded.config import PlatoonConfig
from ppc_embedded.controller import Status
from ppc_embedded.law import funnel_margin, performance

__all__ = ["Metrics", "Tracker"]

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

    def as_dict(self) -> dict:
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()
        }


class Tracker:
    """Extremes and integrals over every tick, fed in chunks of ticks (vectorised per chunk)."""

    def __init__(self, config: PlatoonConfig, t_s: float, t_end: float = math.inf) -> None:
        f = config.funnels
        n = config.vehicles
        self.desired = np.array([x.desired_gap for x in f])
        self.offsets = np.cumsum(self.desired)  # Delta_{0,i}
        self.m_lower = np.array([x.m_lower for x in f])
        self.m_upper = np.array([x.m_upper for x in f])
        self.floor = np.array([x.floor for x in f])
        self.decay = np.array([x.decay for x in f])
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

    def update(self, t, dt: float, p, v, output, flags) -> None:
        """Fold in ticks at times ``t`` (K,) with states p, v (K, N+1), output, flags (K, N)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        p, v = np.atleast_2d(p), np.atleast_2d(v)
        output, flags = np.atleast_2d(output), np.atleast_2d(flags)
        gaps = p[:, :-1] - p[:, 1:]
        rho = performance(t[:, None], 1.0, self.floor, self.decay, xp=np)
        margin = funnel_margin((gaps - self.desired) / rho, self.m_lower, self.m_upper, xp=np)
        np.minimum(self.margin, margin.min(axis=0), out=self.margin)
        violated = (margin <= 0.0) | ((flags & FUNNEL) != 0)
        first = violated.argmax(axis=0)
        new = violated.any(axis=0) & np.isnan(self.first_violation)
        self.first_violation[new] = t[first[new]]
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
        e = p[:, :1] - p[:, 1:] - self.offsets  # e_{p0,i}
        de = v[:, :1] - v[:, 1:]
        energy = ((e * e).sum(axis=1) + (de * de).sum(axis=1)) * (dt / self.n)
        transient = t < self.t_s
        self.e_ts += float(energy[transient].sum())
        self.e_ss += float(energy[~transient & (t < self.t_end - 1e-9)].sum())

    def metrics(self) -> Metrics:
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
        )
