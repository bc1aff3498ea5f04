"""The report of a campaign: verdict, violation probability bound, worst runs, plots, Markdown.

The violation probability is bounded with the exact binomial (Clopper-Pearson) interval: with
``k`` violations in ``n`` independent runs, the upper end of the two-sided ``confidence``
interval is the ``1 - (1 - confidence) / 2`` quantile of ``Beta(k + 1, n - k)`` (1 if k = n);
for k = 0 it is ``1 - (alpha / 2)^(1/n)``, 0.00368 for 0 of 1000 at 95% (Clopper & Pearson,
Biometrika 26(4), 1934). It holds for the scenario distribution the campaign draws from, not
beyond it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Summary", "clopper_pearson_upper", "summarise", "write_report"]


def clopper_pearson_upper(violations: int, runs: int, confidence: float = 0.95) -> float:
    """Upper end of the exact two-sided ``confidence`` interval of a binomial proportion."""
    if not 0 <= violations <= runs:
        raise ValueError(f"need 0 <= violations <= runs, got {violations} of {runs}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if violations == runs:
        return 1.0
    from scipy.stats import beta

    return float(beta.ppf(1 - (1 - confidence) / 2, violations + 1, runs - violations))


@dataclass
class Summary:
    """What a campaign's rows say (``ok``: every run finished, held, kept ``margin``)."""

    runs: int
    completed: int  # runs without an error
    errors: list[int]
    violations: list[int]  # funnel lost or gap limits violated
    thin: list[int]  # held but closer than ``margin`` to an edge
    margin: float
    upper_95: float
    worst: list[int] = field(default_factory=list)  # errors first, then by margin
    margins: list[float] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    closest: float = math.nan

    @property
    def ok(self) -> bool:
        return self.runs > 0 and not (self.errors or self.violations or self.thin)

    def format(self) -> str:
        lines = [
            f"{self.runs} runs, {self.completed} completed, {len(self.errors)} failed",
            f"funnel or gap violations: {len(self.violations)} of {self.completed}; "
            f"violation probability <= {self.upper_95:.3g} (Clopper-Pearson 95%)",
            f"closest funnel margin {100 * self.closest:.1f}% of the width "
            f"({len(self.thin)} held runs below the required {100 * self.margin:.0f}%)",
            "verdict: " + ("OK" if self.ok else "NO"),
        ]
        return "\n".join(lines)


def summarise(rows: list[dict], margin: float = 0.05) -> Summary:
    """The :class:`Summary` of the Parquet rows of a campaign."""
    rows = sorted(rows, key=lambda r: r["run"])
    errors = [r["run"] for r in rows if r["error"] is not None]
    good = [r for r in rows if r["error"] is None]
    violations = [r["run"] for r in good if not (r["held"] and r["gaps_ok"])]
    thin = [r["run"] for r in good if r["held"] and r["gaps_ok"] and r["margin"] < margin]
    by_margin = sorted(good, key=lambda r: -math.inf if r["margin"] != r["margin"] else r["margin"])
    return Summary(
        runs=len(rows),
        completed=len(good),
        errors=errors,
        violations=violations,
        thin=thin,
        margin=margin,
        upper_95=clopper_pearson_upper(len(violations), len(good)) if good else 1.0,
        worst=errors + [r["run"] for r in by_margin],
        margins=[float(r["margin"]) for r in good],
        seeds=[int(r["simulation.seed"]) for r in good if r.get("simulation.seed") is not None],
        closest=float(by_margin[0]["margin"]) if by_margin else math.nan,
    )


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_margins(rows: list[dict], parameters: list[str], out: Path) -> list[Path]:
    """``margins.png`` (histogram) and ``margin_vs_parameters.png`` (one panel per parameter)."""
    plt = _pyplot()
    good = [r for r in rows if r["error"] is None]
    margins = np.array([r["margin"] for r in good], dtype=float)
    held = np.array([bool(r["held"]) for r in good])
    paths = []
    finite = np.isfinite(margins)  # NaN: the run diverged
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    if finite.any():
        shown, kept = margins[finite], held[finite]
        bins = np.linspace(min(0.0, shown.min()), max(1.0, shown.max()), 41)
        ax.hist(
            [shown[kept], shown[~kept]],
            bins=bins,
            stacked=True,
            label=["held", "lost"],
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
    swept = [p for p in parameters if len({str(r.get(p)) for r in good}) > 1]
    if swept:
        cols = min(3, len(swept))
        rows_n = math.ceil(len(swept) / cols)
        fig, axes = plt.subplots(
            rows_n, cols, figsize=(4.5 * cols, 3.4 * rows_n), constrained_layout=True, squeeze=False
        )
        for ax, name in zip(axes.flat, swept, strict=False):
            values = [r.get(name) for r in good]
            numeric = all(isinstance(v, (int, float)) or v is None for v in values)
            if numeric:
                x = np.array([np.nan if v is None else v for v in values], dtype=float)
            else:
                labels = sorted({str(v) for v in values})
                x = np.array([labels.index(str(v)) for v in values], dtype=float)
                ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
            ax.scatter(x[held], margins[held], s=8, color="tab:blue")
            ax.scatter(x[~held], margins[~held], s=12, color="tab:red", marker="x")
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set(xlabel=name, ylabel="margin")
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(swept) :]:
            ax.set_visible(False)
        paths.append(_save(plt, fig, out / "margin_vs_parameters.png"))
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
) -> Path:
    """Plots and ``report.md`` in ``out``; ``replays``: (YAML, fault note) of the worst runs."""
    plots = plot_margins(rows, parameters, out)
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
        f"{summary.upper_95:.4g} (upper end of the exact two-sided 95% Clopper-Pearson "
        "interval), for scenarios drawn as this campaign draws them.",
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
