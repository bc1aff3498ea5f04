"""The figures of docs/v2v.md: the road leader profiles and the channel's statistics.

python docs/v2v/make_figures.py        # writes docs/v2v/*.png (a few seconds)
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ppc_embedded.sim.leaders import PROFILES, road_leader
from ppc_embedded.sim.models import PaperLeader
from ppc_embedded.sim.v2v import Radio, V2VSpec

HERE = Path(__file__).resolve().parent
STEP = 0.01


def leader_profiles(path: Path) -> None:
    """Speed and acceleration of every road profile with its defaults (and the paper's)."""
    t = np.arange(0.0, 80.0 + STEP / 2, STEP)
    leaders = {name: road_leader(name, {}) for name in PROFILES}
    leaders["traffic_wave (0.3 Hz, 3 m/s)"] = road_leader(
        "traffic_wave", {"frequency": 0.3, "amplitude": 3.0}
    )
    leaders["paper (Section V-A)"] = PaperLeader()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, constrained_layout=True)
    for name, leader in leaders.items():
        v = np.array([leader.speed(x) for x in t])
        a = np.gradient(v, STEP)
        style = {"lw": 1.0, "ls": "--"} if name.startswith("paper") else {"lw": 1.4}
        axes[0].plot(t, v, label=name, **style)
        axes[1].plot(t, a, **style)
    axes[0].set(ylabel="leader speed [m/s]", title="Road leader profiles (defaults)")
    axes[1].set(xlabel="t [s]", ylabel="acceleration [m/s^2]")
    axes[0].legend(fontsize=8, ncol=2)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def channel(path: Path) -> None:
    """Beacon instants of five vehicles and the received/lost beacons of one link (10 Hz, 20 %
    Gilbert-Elliott, mean burst 3) with the burst-length histogram against i.i.d. loss."""
    dt = 0.01
    radio = Radio(V2VSpec(loss=0.2, burst=3.0), 5, np.random.default_rng(2))
    ticks = np.arange(1, 301)
    due = np.array([radio.due(k * dt, dt) for k in ticks])
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), constrained_layout=True)
    ax = axes[0]
    for j in range(5):
        beacons = ticks[due[:, j]] * dt
        lost = np.array([radio.link(j, j + 1, x) is None for x in beacons])
        ax.scatter(beacons[~lost], np.full((~lost).sum(), j), s=12, color="tab:blue")
        ax.scatter(beacons[lost], np.full(lost.sum(), j), s=14, color="tab:red", marker="x")
    ax.set(
        xlabel="t [s]",
        ylabel="sender (0 = leader)",
        title="10 Hz beacons, own phases; x = lost (20 %, bursts of 3)",
        yticks=range(5),
    )
    ax.grid(alpha=0.3)
    ax = axes[1]
    for label, spec in (
        ("Gilbert-Elliott, mean 3", V2VSpec(loss=0.2, burst=3.0)),
        ("i.i.d.", V2VSpec(loss=0.2)),
    ):
        link = Radio(spec, 1, np.random.default_rng(3))
        lost = np.array([link.link(0, 1, 0.0) is None for _ in range(100_000)])
        edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
        runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
        counts = np.bincount(runs)[1:16]
        ax.semilogy(
            range(1, len(counts) + 1),
            counts / counts.sum(),
            "o-",
            label=f"{label}: mean {runs.mean():.2f}",
        )
    ax.set(
        xlabel="lost beacons in a row",
        ylabel="share of the bursts",
        title="Burst lengths (20 % loss)",
    )
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    leader_profiles(HERE / "leader_profiles.png")
    channel(HERE / "channel.png")
    print(f"wrote {HERE / 'leader_profiles.png'}, {HERE / 'channel.png'}")
