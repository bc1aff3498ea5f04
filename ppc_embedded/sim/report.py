"""The report of a campaign: verdict, violation probability bound, worst runs, plots, Markdown.

The violation probability is bounded with the exact binomial (Clopper-Pearson) bound: with
``k`` violations in ``n`` independent runs, the one-sided upper ``confidence`` bound is the
``confidence`` quantile of ``Beta(k + 1, n - k)`` (1 if k = n); for k = 0 it is ``1 - (1 -
confidence)^(1/n)``: 0.312 for 0 of 8, 0.00994 for 0 of 300, 0.00299 for 0 of 1000 at 95%
(Clopper & Pearson, Biometrika 26(4), 1934; for k = 0 the "rule of three", 3/n). It holds for
the scenario distribution the campaign draws from, not beyond it. (Until issue 20 the bound was
the upper end of the two-sided interval, the 97.5% quantile: 0.00368 for 0 of 1000.)

The verdict is three-valued: ``OK`` when every run finished, held its funnels and its gaps in
(Delta_col, Delta_con) with ``margin`` to spare, and the bound is at or below the ``target``;
``NO`` when a run failed, lost a funnel, reached Delta_col or Delta_con, or kept less margin;
``INSUFFICIENT`` ("not enough runs for the target") when nothing failed but the bound is above
the target (:func:`runs_needed` says how many clean runs would do).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "CONFIDENCE",
    "DEFAULT_TARGET",
    "Summary",
    "clopper_pearson_upper",
    "runs_needed",
    "summarise",
    "write_report",
]

CONFIDENCE = 0.95
DEFAULT_TARGET = 0.01  # the bound a campaign must reach for OK (``target:``, ``--target``)


def clopper_pearson_upper(violations: int, runs: int, confidence: float = CONFIDENCE) -> float:
    """One-sided upper ``confidence`` bound of a binomial proportion (exact, Clopper-Pearson)."""
    if not 0 <= violations <= runs:
        raise ValueError(f"need 0 <= violations <= runs, got {violations} of {runs}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if violations == runs:
        return 1.0
    if violations == 0:
        return 1.0 - (1.0 - confidence) ** (1.0 / runs)
    from scipy.stats import beta

    return float(beta.ppf(confidence, violations + 1, runs - violations))


def runs_needed(target: float, confidence: float = CONFIDENCE) -> int:
    """The fewest runs whose bound with no violation is at most ``target``."""
    if not 0 < target < 1:
        raise ValueError(f"target must be in (0, 1), got {target}")
    n = max(1, math.ceil(math.log(1.0 - confidence) / math.log(1.0 - target)))
    while clopper_pearson_upper(0, n, confidence) > target:  # rounding at the boundary
        n += 1
    return n


@dataclass
class Summary:
    """What a campaign's rows say; :attr:`verdict` is OK, NO or INSUFFICIENT (module doc)."""

    runs: int
    completed: int  # runs without an error
    errors: list[int]
    violations: list[int]  # funnel lost or gap limits violated
    thin: list[int]  # held but closer than ``margin`` to an edge
    margin: float
    upper_95: float
    target: float = DEFAULT_TARGET
    worst: list[int] = field(default_factory=list)  # errors first, then by margin
    margins: list[float] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    closest: float = math.nan
    planned: int = 0  # the campaign's runs (more than ``runs`` when it stopped early)
    collisions: list[int] = field(default_factory=list)  # a gap reached Delta_col
    worst_margins: list[float] = field(default_factory=list)  # of ``worst`` (NaN: error)
    min_gap: float = math.nan  # smallest gap of all runs

    @property
    def verdict(self) -> str:
        if self.runs == 0 or self.errors or self.violations or self.thin:
            return "NO"
        return "OK" if self.upper_95 <= self.target else "INSUFFICIENT"

    @property
    def ok(self) -> bool:
        return self.verdict == "OK"

    @property
    def stopped_early(self) -> bool:
        return self.planned > self.runs

    def format(self) -> str:
        lines = [
            f"{self.runs} runs, {self.completed} completed, {len(self.errors)} failed"
            + (
                f"; stopped early, {self.planned - self.runs} of {self.planned} not run: the "
                "verdict could no longer be OK (--keep-going runs them all)"
                if self.stopped_early
                else ""
            ),
            f"funnel or gap violations: {len(self.violations)} of {self.completed} "
            f"({len(self.collisions)} reached Delta_col; smallest gap {self.min_gap:.3f} m); "
            f"violation probability <= {self.upper_95:.3g} (Clopper-Pearson, one-sided "
            f"{100 * CONFIDENCE:g}%), target {self.target:g}",
            f"closest funnel margin {100 * self.closest:.1f}% of the width "
            f"({len(self.thin)} held runs below the required {100 * self.margin:.0f}%)",
        ]
        verdict = self.verdict
        if verdict == "INSUFFICIENT":
            lines.append(
                f"verdict: not enough runs for the target (the bound {self.upper_95:.3g} > "
                f"{self.target:g}; {runs_needed(self.target)} runs without a violation would "
                "reach it)"
            )
        else:
            lines.append(f"verdict: {verdict}")
        return "\n".join(lines)


def summarise(
    rows: list[dict],
    margin: float = 0.05,
    target: float = DEFAULT_TARGET,
    planned: int | None = None,
) -> Summary:
    """The :class:`Summary` of the Parquet rows of a campaign (``planned``: of how many runs)."""
    rows = sorted(rows, key=lambda r: r["run"])
    errors = [r["run"] for r in rows if r["error"] is not None]
    good = [r for r in rows if r["error"] is None]
    violations = [r["run"] for r in good if not (r["held"] and r["gaps_ok"])]
    thin = [r["run"] for r in good if r["held"] and r["gaps_ok"] and r["margin"] < margin]
    by_margin = sorted(good, key=lambda r: -math.inf if r["margin"] != r["margin"] else r["margin"])
    gaps = [r["min_gap"] for r in good if r.get("min_gap") is not None]
    return Summary(
        runs=len(rows),
        completed=len(good),
        errors=errors,
        violations=violations,
        thin=thin,
        margin=margin,
        upper_95=clopper_pearson_upper(len(violations), len(good)) if good else 1.0,
        target=target,
        planned=len(rows) if planned is None else planned,
        worst=errors + [r["run"] for r in by_margin],
        margins=[float(r["margin"]) for r in good],
        seeds=[int(r["simulation.seed"]) for r in good if r.get("simulation.seed") is not None],
        closest=float(by_margin[0]["margin"]) if by_margin else math.nan,
        collisions=[r["run"] for r in good if r.get("collision")],
        worst_margins=[math.nan] * len(errors) + [float(r["margin"]) for r in by_margin],
        min_gap=float(np.nanmin(gaps)) if gaps and not np.all(np.isnan(gaps)) else math.nan,
    )


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


RANDOM_SEEDS = ("simulation.seed",)  # drawn, but not a physical parameter of the scenario
MAX_LABELS = 12  # a categorical panel shows at most this many values (per-vehicle lists: none)


def _panel_values(values: list) -> tuple[np.ndarray, list[str] | None] | None:
    """x of one panel: numbers as they are, anything else as labels (None: too many)."""
    if all((isinstance(v, (int, float)) and not isinstance(v, bool)) or v is None for v in values):
        return np.array([np.nan if v is None else v for v in values], dtype=float), None
    labels = sorted({"-" if v is None else str(v) for v in values})
    if len(labels) > MAX_LABELS:
        return None
    return np.array([labels.index("-" if v is None else str(v)) for v in values], float), labels


def plot_margins(
    rows: list[dict], parameters: list[str], out: Path, collision_gap: float | None = None
) -> list[Path]:
    """``margins.png`` (histogram), ``margin_vs_parameters.png`` and ``min_gap_vs_parameters.png``
    (one panel per physical parameter that varies: leader profile and its parameters, V2V beacon
    rate, latency, loss, burst length, the drawn masses, ...; never a random seed)."""
    plt = _pyplot()
    good = [r for r in rows if r["error"] is None]
    margins = np.array([r["margin"] for r in good], dtype=float)
    failed = np.array([not (r["held"] and r["gaps_ok"]) for r in good], dtype=bool)
    paths = []
    finite = np.isfinite(margins)  # NaN: the run diverged
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    if finite.any():
        shown, kept = margins[finite], ~failed[finite]
        bins = np.linspace(min(0.0, shown.min()), max(1.0, shown.max()), 41)
        ax.hist(
            [shown[kept], shown[~kept]],
            bins=bins,
            stacked=True,
            label=["held", "failed"],
            color=["tab:blue", "tab:red"],
        )
        ax.legend()
    ax.axvline(0.0, color="k", lw=1)
    ax.set(
        xlabel="closest funnel margin (fraction of the width; < 0: left the funnel)",
        ylabel="runs",
        title=f"{len(good)} runs"
        + (f", {int((~finite).sum())} diverged (not shown)" if (~finite).any() else ""),
    )
    paths.append(_save(plt, fig, out / "margins.png"))
    panels = []
    for name in parameters:
        if name in RANDOM_SEEDS:
            continue
        values = [r.get(name) for r in good]
        if len({str(v) for v in values}) < 2:
            continue
        found = _panel_values(values)
        if found is not None:
            panels.append((name, *found))
    if not panels:
        return paths
    gaps = np.array([np.nan if r.get("min_gap") is None else r["min_gap"] for r in good], float)
    for metric, y, label, line in (
        ("margin", margins, "closest funnel margin", 0.0),
        ("min_gap", gaps, "smallest gap [m]", collision_gap),
    ):
        cols = min(3, len(panels))
        rows_n = math.ceil(len(panels) / cols)
        fig, axes = plt.subplots(
            rows_n, cols, figsize=(4.5 * cols, 3.4 * rows_n), constrained_layout=True, squeeze=False
        )
        deep = metric == "margin" and bool(np.nanmin(y, initial=0.0) < -1.0)
        shown = np.maximum(y, -1.0) if deep else y  # far outside: drawn at -1 (a triangle)
        clipped = y < -1.0 if deep else np.zeros(len(y), dtype=bool)
        for ax, (name, x, labels) in zip(axes.flat, panels, strict=False):
            if labels is not None:
                ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
            ax.scatter(x[~failed], shown[~failed], s=8, color="tab:blue", label="held")
            lost = failed & ~clipped
            ax.scatter(x[lost], shown[lost], s=14, color="tab:red", marker="x", label="failed")
            ax.scatter(x[clipped], shown[clipped], s=16, color="tab:red", marker="v")
            if line is not None:
                ax.axhline(line, color="k", lw=0.8)
            ax.set(xlabel=name, ylabel=label + (" (< -1 at -1)" if deep else ""))
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(panels) :]:
            ax.set_visible(False)
        paths.append(_save(plt, fig, out / f"{metric}_vs_parameters.png"))
    return paths


def _save(plt, fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(
    rows: list[dict],
    summary: Summary,
    out: Path,
    *,
    parameters: list[str],
    replays: list[tuple[Path, str]],
    figures: list[Path],
    title: str,
    wall_s: float,
    collision_gap: float | None = None,
) -> Path:
    """Plots and ``report.md`` in ``out``; ``replays``: (YAML, fault note) of the worst runs."""
    plots = plot_margins(rows, parameters, out, collision_gap)
    by_run = {r["run"]: r for r in rows}
    good = [r for r in rows if r["error"] is None]
    busy = sum(r["wall_s"] for r in rows if r["wall_s"] == r["wall_s"])
    vehicle_seconds = sum(r["vehicle_seconds"] for r in good)
    lines = [
        f"# {title}",
        "",
        "```",
        summary.format(),
        "```",
        "",
        f"- {summary.completed} runs simulated {vehicle_seconds:.4g} vehicle-seconds in "
        f"{busy:.4g} s of worker time ({vehicle_seconds / busy if busy else math.nan:.4g} per "
        f"worker-second); this invocation took {wall_s:.4g} s of wall time.",
        f"- Violation probability: {len(summary.violations)} of {summary.completed}, at most "
        f"{summary.upper_95:.4g} (exact one-sided {100 * CONFIDENCE:g}% Clopper-Pearson bound; "
        f"target {summary.target:g}), for scenarios drawn as this campaign draws them.",
        "",
        "## Worst runs",
        "",
        "| run | held | margin | first violation | min gap | max gap | peak abs(u) | saturated "
        "| error | replay |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for path, note in replays:
        run = int(path.stem.split("_")[1])
        r = by_run[run]
        where = (
            "-"
            if r["first_violation_vehicle"] is None
            else f"{r['first_violation_t']:.3f} s, vehicle {r['first_violation_vehicle']}"
        )
        replay = f"`ppc simulate {path}`" + (f" (without the fault: {note})" if note else "")
        lines.append(
            f"| {run} | {r['held']} | {_fmt(r['margin'])} | {where} | {_fmt(r['min_gap'])} | "
            f"{_fmt(r['max_gap'])} | {_fmt(r['peak_u'])} | {_fmt(r['saturation'])} | "
            f"{r['error'] or '-'} | {replay} |"
        )
    lines += ["", "## Figures", ""]
    for path in [*plots, *figures]:
        lines.append(f"![{path.stem}]({path.relative_to(out).as_posix()})")
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return report


def _fmt(value) -> str:
    return "-" if value is None or value != value else f"{value:.4g}"
