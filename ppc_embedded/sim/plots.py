"""Figures matching the paper's: errors in their funnels, control inputs, gaps against limits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ppc_embedded.sim.engine import SimulationResult

__all__ = ["plot_result"]


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_result(result: SimulationResult, out_dir: str | Path, prefix: str = "") -> list[Path]:
    """Write errors.png, inputs.png and gaps.png into ``out_dir``; returns their paths."""
    plt = _figure()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    t = result.t
    n = cfg.vehicles
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, n))
    how = {"sampled": f"{cfg.rate_hz:g} Hz sampled", "accurate": "continuous"}
    title = f"{Path(cfg.source).name}: {cfg.architecture.upper()}, {n} followers, " + how.get(
        result.integrator, f"{cfg.rate_hz:g} Hz, recorded"
    )
    paths = []

    lower, upper = result.funnel_bounds()
    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    for i in range(n):
        ax.plot(t, result.e_p[:, i], color=colours[i], lw=1.0, label=f"$e_{{p_{{{i + 1}}}}}$")
    ax.plot(t, upper.max(axis=1), "k--", lw=1.2, label=r"$\overline{M}\rho_p(t)$")
    ax.plot(t, lower.min(axis=1), "k-.", lw=1.2, label=r"$-\underline{M}\rho_p(t)$")
    ax.set(xlabel="t [s]", ylabel="position error $e_{p_i}$ [m]", title=title)
    span = max(np.abs(result.e_p).max(), 1e-9)
    ax.set_ylim(-1.3 * max(span, -lower.min()), 1.3 * max(span, upper.max()))
    _legend(ax, n)
    _inset_tail(ax, t, result.e_p, lower, upper, colours)
    paths.append(_save(fig, out / f"{prefix}errors.png"))

    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    scale, unit = (1e-3, "kN") if cfg.mode == "dynamic" else (1.0, "m/s")
    for i in range(n):
        ax.plot(t, result.outputs[:, i] * scale, color=colours[i], lw=0.8, label=f"{i + 1}")
    if np.isfinite(cfg.output_limit):
        for sign in (1, -1):
            ax.axhline(sign * cfg.output_limit * scale, color="r", ls="--", lw=1)
    name = "control input $u_i$" if cfg.mode == "dynamic" else "velocity command $v_{d_i}$"
    ax.set(xlabel="t [s]", ylabel=f"{name} [{unit}]", title=title)
    _legend(ax, n)
    paths.append(_save(fig, out / f"{prefix}inputs.png"))

    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    for i in range(n):
        ax.plot(t, result.gaps[:, i], color=colours[i], lw=1.0, label=f"{i}-{i + 1}")
    ax.axhline(cfg.collision_gap, color="r", ls="--", lw=1.2, label=r"$\Delta_{col}$")
    ax.axhline(cfg.connectivity_gap, color="b", ls="--", lw=1.2, label=r"$\Delta_{con}$")
    ax.set(xlabel="t [s]", ylabel="gap $p_{i-1}-p_i$ [m]", title=title)
    _legend(ax, n)
    paths.append(_save(fig, out / f"{prefix}gaps.png"))
    return paths


def _legend(ax, n: int) -> None:
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7, ncol=min(6, max(1, (n + 3) // 4)))


def _inset_tail(ax, t, e_p, lower, upper, colours) -> None:
    """Zoom on the last 30% of the run, where the funnel is narrow (as in the paper's insets)."""
    start = int(0.7 * len(t))
    if len(t) - start < 3:
        return
    inset = ax.inset_axes([0.55, 0.08, 0.4, 0.35])
    for i in range(e_p.shape[1]):
        inset.plot(t[start:], e_p[start:, i], color=colours[i], lw=0.8)
    inset.plot(t[start:], upper[start:].max(axis=1), "k--", lw=1)
    inset.plot(t[start:], lower[start:].min(axis=1), "k-.", lw=1)
    inset.tick_params(labelsize=7)
    inset.grid(alpha=0.3)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
