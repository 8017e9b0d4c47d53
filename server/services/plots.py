"""Server-side session plots (matplotlib PNGs): the dashboard draws no chart itself.

A plot is drawn only when its data change: its ETag is a hash of exactly the data it
shows (`plot_etag`), a request whose If-None-Match names it gets a 304 without drawing,
and drawn PNGs are kept by ETag (`PlotCache`), so an open dashboard that polls every 2 s
costs one drawing per change of the selected session's data, not one per poll.
"""

from __future__ import annotations

import hashlib
import io
import json
import threading
from collections import OrderedDict
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.ticker import MaxNLocator

from server.schemas import SessionPublic

PlotKind = Literal["coverage", "si"]
PLOT_VERSION = 2
"""Part of every ETag: bump when the drawing changes, so browsers drop old PNGs."""


def plot_data(session: SessionPublic, kind: PlotKind) -> dict[str, Any]:
    """What plot `kind` of `session` shows: nothing else may change its ETag."""
    m = session.metrics
    if kind == "coverage":
        return {"done": m.coverage_by_episode, "current": m.current_episode_coverage}
    return {"si": [p.model_dump() for p in m.si], "true_phi": session.true_phi}


def plot_etag(session: SessionPublic, kind: PlotKind) -> str:
    """A strong ETag (quoted) for plot `kind` of `session` as it is now."""
    body = json.dumps([PLOT_VERSION, kind, plot_data(session, kind)], sort_keys=True)
    return '"' + hashlib.sha256(body.encode()).hexdigest()[:32] + '"'


class PlotCache:
    """Drawn PNGs by ETag, the `size` most recently used; `renders` counts drawings."""

    def __init__(self, size: int = 256) -> None:
        self.size = size
        self.renders = 0
        self._pngs: OrderedDict[str, bytes] = OrderedDict()
        self._lock = threading.Lock()

    def png(self, session: SessionPublic, kind: PlotKind, etag: str) -> bytes:
        with self._lock:
            hit = self._pngs.get(etag)
            if hit is not None:
                self._pngs.move_to_end(etag)
                return hit
        png = session_plot_png(session, kind)  # outside the lock: drawing takes a while
        with self._lock:
            self.renders += 1
            self._pngs[etag] = png
            while len(self._pngs) > self.size:
                self._pngs.popitem(last=False)
        return png


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """Whether an If-None-Match header names `etag` (or is `*`)."""
    if not if_none_match:
        return False
    tags = [t.strip().removeprefix("W/") for t in if_none_match.split(",")]
    return "*" in tags or etag in tags


MIN_X_SPAN = 5
"""An x axis (episodes, preference answers) spans at least 5 whole numbers: a first
point sits at the left of a readable axis instead of alone on one running 0.96-1.04."""


def _integer_x(ax: Axes, first: int, last: int) -> None:
    ax.set_xlim(first - 0.5, max(last, first + MIN_X_SPAN - 1) + 0.5)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))


def _padded_y(ax: Axes, values: list[float], min_span: float) -> None:
    """Y limits around `values` with a margin, at least `min_span` tall."""
    if not values:
        return
    lo, hi = min(values), max(values)
    pad = max((hi - lo) * 0.1, (min_span - (hi - lo)) / 2, 0.0)
    ax.set_ylim(lo - pad, hi + pad)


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
        last = len(episodes) + (m.current_episode_coverage is not None)
        _integer_x(ax, 1, last)
        ax.set_xlabel("episode")
        ax.set_ylabel("fraction of cells wiped")
        if not last:
            ax.text(
                0.5,
                0.5,
                "Coverage per episode appears here\nafter the first feedback step",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
    else:
        steps = [p.step for p in m.si]
        ax.plot(steps, [p.estimate for p in m.si], marker="o", color="#0b5cad", label="SI estimate")
        if session.true_phi is not None:
            ax.axhline(session.true_phi, color="#1a7f37", ls="--", label="true φ")
        _integer_x(ax, 0, max(steps, default=0))  # step 0: the estimate before any answer
        shown = [p.estimate for p in m.si]
        if session.true_phi is not None:
            shown.append(session.true_phi)
        # At least 2 % of the values' size tall (0.02 m of desk height, 0.02 kg per kg).
        _padded_y(ax, shown, 0.02 * max((abs(v) for v in shown), default=1.0))
        ax.set_xlabel("preference answers")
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
            twin.set_ylim(0, max(e for _, e in errors) * 1.15 or 1.0)
        if not steps:
            ax.text(
                0.5,
                0.5,
                "The SI estimate appears here\nafter the first preference answer",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
        ax.legend(loc="upper left", fontsize=8, frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
