"""Server-side session plots (matplotlib PNGs): the dashboard draws no chart itself."""

from __future__ import annotations

import io
from typing import Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from server.schemas import SessionPublic

PlotKind = Literal["coverage", "si"]


def session_plot_png(session: SessionPublic, kind: PlotKind) -> bytes:
    """Coverage per episode, or the SI estimate (with the true φ) and its error per step."""
    fig, ax = plt.subplots(figsize=(4.8, 3.0), dpi=100)
    m = session.metrics
    if kind == "coverage":
        episodes = list(range(1, len(m.coverage_by_episode) + 1))
        ax.plot(
            episodes, m.coverage_by_episode, marker="o", color="#0b5cad", label="finished episodes"
        )
        if m.current_episode_coverage is not None:
            # The episode under way, so the plot moves with every answer.
            ax.plot(
                [len(episodes) + 1],
                [m.current_episode_coverage],
                marker="o",
                markerfacecolor="white",
                color="#0b5cad",
                ls="none",
                label="current episode",
            )
            ax.legend(loc="lower right", fontsize=8, frameon=False)
        ax.set_ylim(0, 1.05)
        ax.set_xlabel("episode")
        ax.set_ylabel("fraction of cells wiped")
        if not episodes and m.current_episode_coverage is None:
            ax.text(0.5, 0.5, "no step answered yet", ha="center", transform=ax.transAxes)
    else:
        steps = [p.step for p in m.si]
        ax.plot(steps, [p.estimate for p in m.si], marker="o", color="#0b5cad", label="SI estimate")
        if session.true_phi is not None:
            ax.axhline(session.true_phi, color="#1a7f37", ls="--", label="true φ")
        ax.set_xlabel("preference step")
        ax.set_ylabel("φ estimate")
        errors = [(p.step, p.error) for p in m.si if p.error is not None]
        if errors:
            twin = ax.twinx()
            twin.plot(
                [s for s, _ in errors],
                [e for _, e in errors],
                color="#b3261e",
                alpha=0.7,
                label="|error|",
            )
            twin.set_ylabel("|error|", color="#b3261e")
        if not steps:
            ax.text(0.5, 0.5, "no preference answered yet", ha="center", transform=ax.transAxes)
        ax.legend(loc="upper left", fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
