"""Figures matching the paper's: errors in their funnels, control inputs, gaps against limits,
and the string-stability picture of the platoon literature (peak error and peak input against
the position in the string).

Lines are drawn from at most ``MAX_POINTS`` points, and from at most ``TOTAL_POINTS`` over all
followers: longer recordings are reduced to the min and max of each time bucket (an envelope:
peaks survive, which striding would drop). ``string.png`` uses the metrics, which saw every
tick."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ppc_embedded.sim.engine import SimulationResult

__all__ = ["MAX_POINTS", "envelope", "plot_result"]

MAX_POINTS = 2000
TOTAL_POINTS = 60_000  # Agg draws 150 lines of 2000 zig-zag points in ~10 s: share a budget
LEGEND_MAX = 12  # more followers: a colour bar instead of a legend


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
    n = cfg.vehicles
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, n))
    how = {"sampled": f"{cfg.rate_hz:g} Hz sampled", "accurate": "continuous"}
    title = f"{Path(cfg.source).name}: {cfg.architecture.upper()}, {n} followers, " + how.get(
        result.integrator, f"{cfg.rate_hz:g} Hz, recorded"
    )
    paths = []

    points = max(200, min(MAX_POINTS, TOTAL_POINTS // n))
    t, e_p, outputs, gaps = envelope(
        result.t, result.e_p, result.outputs, result.gaps, points=points
    )
    lower, upper = result.funnel_bounds()
    _, lower, upper = envelope(result.t, lower, upper, points=points)
    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    _lines(ax, t, e_p, colours, 1.0, [f"$e_{{p_{{{i + 1}}}}}$" for i in range(n)])
    ax.plot(t, upper.max(axis=1), "k--", lw=1.2, label=r"$\overline{M}\rho_p(t)$")
    ax.plot(t, lower.min(axis=1), "k-.", lw=1.2, label=r"$-\underline{M}\rho_p(t)$")
    ax.set(xlabel="t [s]", ylabel="position error $e_{p_i}$ [m]", title=title)
    span = max(np.abs(e_p).max(), 1e-9)
    ax.set_ylim(-1.3 * max(span, -lower.min()), 1.3 * max(span, upper.max()))
    _legend(plt, ax, n)
    _inset_tail(ax, t, e_p, lower, upper, colours)
    paths.append(_save(fig, out / f"{prefix}errors.png"))

    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    scale, unit = (1e-3, "kN") if cfg.mode == "dynamic" else (1.0, "m/s")
    _lines(ax, t, outputs * scale, colours, 0.8, [f"{i + 1}" for i in range(n)])
    if np.isfinite(cfg.output_limit):
        for sign in (1, -1):
            ax.axhline(sign * cfg.output_limit * scale, color="r", ls="--", lw=1)
    name = "control input $u_i$" if cfg.mode == "dynamic" else "velocity command $v_{d_i}$"
    ax.set(xlabel="t [s]", ylabel=f"{name} [{unit}]", title=title)
    _legend(plt, ax, n)
    paths.append(_save(fig, out / f"{prefix}inputs.png"))

    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    _lines(ax, t, gaps, colours, 1.0, [f"{i}-{i + 1}" for i in range(n)])
    ax.axhline(cfg.collision_gap, color="r", ls="--", lw=1.2, label=r"$\Delta_{col}$")
    ax.axhline(cfg.connectivity_gap, color="b", ls="--", lw=1.2, label=r"$\Delta_{con}$")
    ax.set(xlabel="t [s]", ylabel="gap $p_{i-1}-p_i$ [m]", title=title)
    _legend(plt, ax, n)
    paths.append(_save(fig, out / f"{prefix}gaps.png"))
    paths.append(_string_figure(plt, result, title, scale, unit, out / f"{prefix}string.png"))
    return paths


def envelope(t: np.ndarray, *series: np.ndarray, points: int = MAX_POINTS):
    """``(t, *series)`` reduced to at most ``points`` samples: per bucket of samples, its first
    time twice with the min and the max of each column (shorter input is returned as it is)."""
    size = -(-len(t) // (points // 2))  # samples per bucket
    if size <= 1 or len(t) <= points:
        return (t, *series)
    buckets = len(t) // size
    whole = buckets * size
    times = np.repeat(t[:whole:size], 2)
    reduced = []
    for y in series:
        blocks = y[:whole].reshape(buckets, size, -1)
        pair = np.stack([blocks.min(axis=1), blocks.max(axis=1)], axis=1)
        reduced.append(pair.reshape(2 * buckets, -1))
    return (times, *reduced)


def _string_figure(plt, result: SimulationResult, title: str, scale: float, unit: str, path):
    """Peak abs(e_i) after t_s and peak abs(u_i) against the position i in the string."""
    m = result.metrics
    position = np.arange(1, result.config.vehicles + 1)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    top.plot(position, m.peak_error, "o-", ms=3)
    top.set(ylabel=rf"peak $|e_{{p_i}}|$, t $\geq$ {m.t_s:g} s [m]")
    verdict = "string stable" if m.string_stable else "string UNSTABLE"
    top.set_title(
        f"{title}\n$\\max_i \\|e_i\\|_\\infty / \\|e_1\\|_\\infty$ = "
        f"{m.amplification_inf:.3g} (L2 {m.amplification_l2:.3g}): {verdict}",
        fontsize=9,
    )
    bottom.plot(position, m.max_abs_output * scale, "s-", ms=3, color="C1")
    if np.isfinite(result.config.output_limit):
        bottom.axhline(result.config.output_limit * scale, color="r", ls="--", lw=1)
    bottom.set(xlabel="position in the string i", ylabel=f"peak |output| [{unit}]")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _lines(ax, t: np.ndarray, y: np.ndarray, colours, width: float, labels) -> None:
    """One line per column; beyond LEGEND_MAX columns one LineCollection (a single artist:
    Agg draws it far faster than as many Line2D) and no labels."""
    if y.shape[1] <= LEGEND_MAX:
        for i in range(y.shape[1]):
            ax.plot(t, y[:, i], color=colours[i], lw=width, label=labels and labels[i])
        return
    from matplotlib.collections import LineCollection

    segments = np.stack([np.broadcast_to(t[:, None], y.shape), y], axis=-1).transpose(1, 0, 2)
    ax.add_collection(LineCollection(segments, colors=colours, linewidths=width))
    ax.autoscale_view()


def _legend(plt, ax, n: int) -> None:
    ax.grid(alpha=0.3)
    if n <= LEGEND_MAX:
        ax.legend(loc="upper right", fontsize=7, ncol=min(6, max(1, (n + 3) // 4)))
        return
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap(plt.cm.viridis(np.linspace(0.0, 0.9, n)))  # the lines' colours
    colours = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0.5, n + 0.5))
    ax.figure.colorbar(colours, ax=ax, label="follower i", pad=0.01)


def _inset_tail(ax, t, e_p, lower, upper, colours) -> None:
    """Zoom on the last 30% of the run, where the funnel is narrow (as in the paper's insets)."""
    start = int(0.7 * len(t))
    if len(t) - start < 3:
        return
    inset = ax.inset_axes([0.55, 0.08, 0.4, 0.35])
    _lines(inset, t[start:], e_p[start:], colours, 0.8, None)
    inset.plot(t[start:], upper[start:].max(axis=1), "k--", lw=1)
    inset.plot(t[start:], lower[start:].min(axis=1), "k-.", lw=1)
    inset.tick_params(labelsize=7)
    inset.grid(alpha=0.3)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
