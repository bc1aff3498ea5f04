"""The column layout of a platoon run (:mod:`ppc_embedded.sim.runfile`), standard library only,
so that a node on a vehicle (no numpy) can log its ticks in the same layout."""

from __future__ import annotations

__all__ = ["PER_FOLLOWER", "column_names"]

PER_FOLLOWER = ("gap", "u", "flags")


def column_names(vehicles: int, extra: tuple[str, ...] = ()) -> list[str]:
    """``t, p0..pN, v0..vN`` (0 = leader), then ``gap, u, flags`` and ``extra`` per follower."""
    names = ["t"] + [f"p{i}" for i in range(vehicles + 1)] + [f"v{i}" for i in range(vehicles + 1)]
    for prefix in (*PER_FOLLOWER, *extra):
        names += [f"{prefix}{i}" for i in range(1, vehicles + 1)]
    return names
