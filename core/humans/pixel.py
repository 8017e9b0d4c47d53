"""The pixel teacher: a simulated participant that sees only what the browser receives.

It is handed the MP4 bytes of each clip and the query's JSON (as GET /api/v1/session/next
serves it) and nothing else: no true φ, no clip outcome, no simulation state. It decodes
the frames and reads them as a person would:

- wipe: the force bar on the right (fill height on its square-root scale, read against
  the labelled 1 N / 60 N marks and the "aim" mark; fill colour: green in the safe band,
  red above it) and, when the sponge never touches, how far it hovers above its shadow
  in the contact inset (top-left);
- push: in the top-down inset, where the cube (red) comes to rest against the target
  (green), along the line it came in on, with the cube's own 5 cm as the ruler;
- a feedback step: whether the arm moved (a wall bump holds a still frame) and, from the
  grid view in the JSON, whether the cell it moved to was already wiped.

What it reads becomes a `ClipOutcome` or `StepOutcome`, so the teachers of
`core.humans` (mistake rate, B-Pref, feedback mistakes) answer on top of it:
"pixel" (a visible-outcome teacher, no mistakes), "pixel:0.1" (mistake rate 0.1),
"pixel:bpref:beta=..,eps=.." or, for feedback, "pixel:scripted:eps=..,indifference=..".
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import av
import numpy as np
from numpy.typing import NDArray

from core.humans.base import FeedbackTeacher, PreferenceAnswer, PreferenceTeacher
from core.humans.outcomes import PUSH_GOOD_STOP, ClipOutcome, StepOutcome
from core.humans.registry import make_feedback_teacher, make_preference_teacher
from core.types import Task, check_task

Frames = NDArray[np.uint8]
"""(T, H, W, 3) RGB frames of one clip."""

CUBE_SIZE_M = 0.05
"""The push cube's side, what a viewer knows the scale by."""
NOT_IN_VIEW_M = 0.2
"""How far from the target a cube counts while it is outside the push inset (which
shows about 0.16 m either side of the target)."""
HOVER_FIRST_N = 6.0
HOVER_N_PER_PX = 1.1
"""A hovering sponge's press error beyond the whole aim (N): HOVER_FIRST_N once any desk
shows between it and its shadow in the contact inset (the first ~12 mm of hover show
none), then HOVER_N_PER_PX per pixel (~2.2 mm) more; half of HOVER_FIRST_N while none
shows. Set on the tuning clips (clip seed 3, truths 0.77 and 0.805 m), so that hovering
too high by some amount looks as wrong as pressing too low by the same amount."""
MOVES: dict[str, tuple[int, int]] = {
    "up": (1, 0),
    "down": (-1, 0),
    "left": (0, 1),
    "right": (0, -1),
}
"""(Δrow, Δcol) of each move name in the grid view, as the page draws it."""
STILL_LEVEL = 2.0
"""Mean absolute grey-level change between a step clip's first and last frame below which
the arm did not move (a wall bump's clip repeats one frame; H.264 noise is ~0.3)."""


def decode_frames(mp4: bytes) -> Frames:
    """Every frame of an MP4 as RGB, decoded with PyAV (as the browser would play it)."""
    try:
        with av.open(io.BytesIO(mp4), mode="r") as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    except av.error.FFmpegError as err:
        raise ValueError(f"the clip is not a playable MP4: {err}") from None
    if not frames:
        raise ValueError("the clip holds no video frames")
    return np.stack(frames)


# -- reading the frame's furniture ------------------------------------------------------------


def _luma(img: NDArray[Any]) -> NDArray[np.float32]:
    """Brightness (Rec. 601): H.264 keeps it at full resolution, unlike colour."""
    x = img.astype(np.float32)
    return np.asarray(0.299 * x[..., 0] + 0.587 * x[..., 1] + 0.114 * x[..., 2])


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, end) of each run of True in a 1-D mask."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@dataclass(frozen=True)
class ForceBar:
    """Where the force bar is in the frame and how its scale reads."""

    x0: int
    x1: int
    y0: int
    y1: int
    """The bar's inside: columns [x0, x1), rows [y0, y1); zero force is row y1."""
    k: float
    """sqrt(force / N) per pixel of fill, from the 1 N and 60 N marks."""
    aim: float | None
    """The aim mark's force (N), None where the bar has none (push)."""
    mark_rows: frozenset[int]

    def fill(self, frame: Frames) -> tuple[int, str]:
        """(pixels of fill above zero, its colour: "green", "red" or "none")."""
        cx = (self.x0 + self.x1) // 2
        strip = frame[self.y0 : self.y1, max(self.x0 + 2, cx - 2) : min(self.x1 - 2, cx + 3)]
        px = np.median(strip.astype(np.float32), axis=1)
        r, g, b = px[:, 0], px[:, 1], px[:, 2]
        green = (g > 140) & (g > r + 70) & (g > b + 60)
        red = (r > 150) & (r > g + 90) & (r > b + 90)
        top = self.y1
        for y in range(self.y1 - 1, self.y0 - 1, -1):
            i = y - self.y0
            if green[i] or red[i]:
                top = y
            elif y not in self.mark_rows:
                break
        n = self.y1 - top
        if n == 0:
            return 0, "none"
        part = slice(top - self.y0, self.y1 - self.y0)
        return n, "red" if red[part].sum() > green[part].sum() else "green"

    def force(self, pixels: int) -> float:
        return float((self.k * pixels) ** 2)


def find_force_bar(frames: Frames) -> ForceBar:
    """Find the bar in the right fifth of the frame by its light frame lines and read its
    scale from the white (1 N), red (60 N) and cyan (aim) marks to its left."""
    mean = frames.mean(axis=0)
    h, w = mean.shape[:2]
    left = w - w // 5
    light = (_luma(mean) > 170) & (_luma(mean) < 230)
    lines = light[:, left:].sum(axis=0) >= 0.5 * h
    cols = np.flatnonzero(lines) + left
    if cols.size < 2:
        raise ValueError("no force bar in the frame")
    xl, xr = int(cols.min()), int(cols.max())
    # The frame line, bridged where a mark crosses it.
    rows = _runs(light[:, xl])
    merged = [rows[0]]
    for start, stop in rows[1:]:
        if start - merged[-1][1] <= 2:
            merged[-1] = (merged[-1][0], stop)
        else:
            merged.append((start, stop))
    y_top, y_bot = max(merged, key=lambda r: r[1] - r[0])
    x0, x1, y0, y1 = xl + 1, xr, y_top + 1, y_bot - 1
    side = mean[y0:y1, max(0, x0 - 4) : x0 - 1].astype(np.float32)
    r, g, b = side[..., 0], side[..., 1], side[..., 2]

    def row_of(mask: NDArray[np.bool_]) -> float | None:
        hit = np.flatnonzero(mask.any(axis=1))
        return None if hit.size == 0 else float(np.median(hit)) + y0

    white = row_of((r > 200) & (g > 200) & (b > 200))
    red = row_of((r > 140) & (r > g + 50) & (r > b + 50))
    cyan = row_of((b > 170) & (g > 140) & (r < 160))
    if white is None or red is None:
        raise ValueError("the force bar's 1 N and 60 N marks are not visible")
    lo, hi = y1 - white, y1 - red
    k = (1.0 * lo + math.sqrt(60.0) * hi) / (lo * lo + hi * hi)
    marks = {round(v) + d for v in (white, red, cyan) if v is not None for d in (-1, 0, 1)}
    aim = None if cyan is None else float((k * (y1 - cyan)) ** 2)
    return ForceBar(x0, x1, y0, y1, k, aim, frozenset(marks))


@dataclass(frozen=True)
class InsetBox:
    """The close inset view in the frame's top-left corner: rows [y0, y1), columns [x0, x1)."""

    x0: int
    x1: int
    y0: int
    y1: int

    def crop(self, frames: Frames) -> Frames:
        return frames[:, self.y0 : self.y1, self.x0 : self.x1]


def _amber(img: NDArray[Any]) -> NDArray[np.bool_]:
    x = img.astype(np.int16)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    return (r > 190) & (g > 150) & (b < 120) & (r - b > 110)


def find_inset(frames: Frames) -> InsetBox | None:
    """The inset's amber border, found from the corner (None when the clip has none)."""
    first = frames[0]
    h, w = first.shape[:2]
    for m in range(1, 6):
        row = _runs(_amber(first[m, : w // 2]))
        col = _runs(_amber(first[: h // 2, m]))
        if row and col and row[0][0] <= m + 1 and col[0][0] <= m + 1:
            x_end, y_end = row[0][1], col[0][1]
            if x_end - m > 20 and y_end - m > 15:
                return InsetBox(m + 2, x_end - 2, m + 2, y_end - 2)
    return None


# -- what a clip shows ------------------------------------------------------------------------


def hover_px(frame: Frames) -> int:
    """How many rows of desk show between the sponge (grey: not touching) and its shadow
    (near black) in the centre columns of one inset frame; 0 on contact."""
    h, w = frame.shape[:2]
    px = np.median(frame[:, w // 2 - w // 12 : w // 2 + w // 12].astype(np.float32), axis=1)
    dark = np.flatnonzero(px.max(axis=1) < 60)
    dark = dark[dark > h // 4]
    if dark.size == 0:
        return 0
    shadow_top = int(dark[-1])
    while shadow_top - 1 in dark:
        shadow_top -= 1
    grey = (np.ptp(px, axis=1) < 25) & (px.max(axis=1) > 90) & (px.max(axis=1) < 210)
    above = np.flatnonzero(grey[:shadow_top])
    return 0 if above.size == 0 else max(0, shadow_top - int(above[-1]) - 1)


@dataclass(frozen=True)
class SeenWipe(ClipOutcome):
    """A wipe clip as the pixel teacher scores it: how far the press is from the aim in
    the clip's second half (what the first half shows is the common descent)."""

    seen_score: float = 0.0

    @property
    def score(self) -> float:
        return self.seen_score


def read_wipe(frames: Frames) -> ClipOutcome:
    """How far from the aim the sponge presses, frame by frame over the clip's second
    half: |F - aim| (N) from the force bar while it touches, and while it hovers the
    whole aim and more the further it is from its shadow (`HOVER_N_PER_PX`)."""
    bar = find_force_bar(frames)
    if bar.aim is None:
        raise ValueError("a wipe clip's force bar shows an aim mark")
    box = find_inset(frames)
    judged = frames[len(frames) // 2 :]
    insets = box.crop(judged) if box is not None else None
    in_band, errors = [], []
    for t, frame in enumerate(judged):
        pixels, colour = bar.fill(frame)
        in_band.append(float(colour == "green"))
        if colour != "none":
            errors.append(abs(bar.force(pixels) - bar.aim))
        else:
            hover = 0 if insets is None else hover_px(insets[t])
            extra = HOVER_FIRST_N + HOVER_N_PER_PX * hover if hover else HOVER_FIRST_N / 2
            errors.append(bar.aim + extra)
    n = len(errors)
    scores = tuple(-e / (bar.aim * n) for e in errors)
    return SeenWipe(
        "wipe",
        contact_in_band_fraction=float(np.mean(in_band)),
        force_deviation=float(np.mean(errors)) / bar.aim,
        frame_scores=scores,
        seen_score=float(sum(scores)),
    )


def _blob(frame: Frames, mask: NDArray[np.bool_], min_px: int = 6) -> tuple[float, float, int]:
    """(x, y, area) of a colour blob; area 0 when too few pixels show."""
    ys, xs = np.nonzero(mask)
    if ys.size < min_px:
        return math.nan, math.nan, 0
    return float(xs.mean()), float(ys.mean()), int(ys.size)


def _cube_mask(img: Frames) -> NDArray[np.bool_]:
    x = img.astype(np.int16)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    return (r > 150) & (r > g + 75) & (r > b + 75)


def _target_mask(img: Frames) -> NDArray[np.bool_]:
    x = img.astype(np.int16)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    return (g > 150) & (g > r + 60) & (g > b + 60)


def read_push(frames: Frames) -> ClipOutcome:
    """Where the cube stops against the target, in the top-down inset, in metres."""
    box = find_inset(frames)
    if box is None:
        raise ValueError("a push clip shows the target in a top-down inset")
    inset = box.crop(frames)
    tx, ty, t_area = _blob(inset[0], _target_mask(inset[0]), min_px=3)
    far = NOT_IN_VIEW_M
    if t_area == 0:
        raise ValueError("the push target is not visible in the inset")
    track = [_blob(f, _cube_mask(f)) for f in inset]
    seen = [(x, y, a) for x, y, a in track if a > 0]
    if not seen:
        return ClipOutcome("push", final_distance=far, frame_scores=tuple(-far for _ in track))
    # The ruler: the cube's top face is 5 cm across (its largest view, unoccluded).
    metres_per_px = CUBE_SIZE_M / math.sqrt(max(a for _, _, a in seen))
    fx, fy, _ = seen[-1]
    sx, sy, _ = seen[0]
    line = np.array([tx - sx, ty - sy])
    norm = float(np.linalg.norm(line))
    offset = np.array([fx - tx, fy - ty]) * metres_per_px
    along = float(offset @ line / norm) if norm > 1.0 else 0.0
    distance = float(np.linalg.norm(offset))
    scores = tuple(
        -far if a == 0 else -math.hypot(x - tx, y - ty) * metres_per_px for x, y, a in track
    )
    return ClipOutcome(
        "push",
        final_distance=distance,
        frame_scores=scores,
        final_overshoot=along,
        expected_overshoot=PUSH_GOOD_STOP,
    )


READERS = {"wipe": read_wipe, "push": read_push}


def read_step(frames: Frames, view: Mapping[str, Any]) -> StepOutcome:
    """A feedback step from its clip (did the arm move?) and the grid view of the JSON
    (was the cell moved to already wiped?)."""
    moved = float(np.abs(frames[-1].astype(np.float32) - frames[0]).mean()) > STILL_LEVEL
    dr, dc = MOVES[str(view["move"])]
    r, c = view["before"]["cell"]
    dest = [r + dr, c + dc]
    on_grid = 0 <= dest[0] < int(view["rows"]) and 0 <= dest[1] < int(view["cols"])
    if not (moved and on_grid):
        return StepOutcome(False, False, True, int(view["step_index"]))
    revisit = dest in [list(cell) for cell in view["before"]["wiped"]]
    return StepOutcome(not revisit, revisit, False, int(view["step_index"]))


# -- the teacher --------------------------------------------------------------------------------


def _inner(spec: str) -> str:
    """The teacher spec after "pixel": "" -> "visible", "0.1" -> "mistake:0.1"."""
    if not spec:
        return ""
    try:
        float(spec)
    except ValueError:
        return spec
    return f"mistake:{spec}"


@dataclass
class PixelTeacher:
    """Answers a query from its clips' bytes and its JSON only (see the module docstring).

    `task` is the study's task, which a participant is told on joining."""

    task: Task
    spec: str = "pixel"
    preference: PreferenceTeacher = field(init=False)
    feedback_teacher: FeedbackTeacher = field(init=False)

    def __post_init__(self) -> None:
        self.task = check_task(self.task)
        name, _, body = self.spec.strip().partition(":")
        if name != "pixel":
            raise ValueError(f"a pixel teacher spec starts with 'pixel', got {self.spec!r}")
        inner = _inner(body.strip())
        self.preference = make_preference_teacher(inner or "visible")
        if not self.preference.needs_clips:
            raise ValueError(
                f"teacher spec {self.spec!r}: a pixel teacher judges clips; "
                f"{inner!r} answers from the truth"
            )
        self.feedback_teacher = make_feedback_teacher(inner if _feedback_spec(inner) else "perfect")

    def outcomes(self, clips: Sequence[bytes]) -> list[ClipOutcome]:
        """What each clip shows, as the teachers of `core.humans` judge it."""
        return [READERS[self.task](decode_frames(mp4)) for mp4 in clips]

    def prefer(
        self, query: Mapping[str, Any], clips: Sequence[bytes], rng: np.random.Generator
    ) -> PreferenceAnswer:
        """The answer to a preference query: `clips` are the bytes of `query["clips"]`, in order."""
        if len(clips) != len(query["clips"]):
            raise ValueError(f"query shows {len(query['clips'])} clips, got {len(clips)}")
        return self.preference.prefer(self.outcomes(clips), rng)

    def step(self, query: Mapping[str, Any], clip: bytes) -> StepOutcome:
        """What a feedback step's clip and grid view show."""
        view = query.get("feedback")
        if view is None:
            raise ValueError("a feedback query carries its grid view")
        return read_step(decode_frames(clip), view)

    def feedback(self, query: Mapping[str, Any], clip: bytes, rng: np.random.Generator) -> int:
        """The verdict on a feedback step from its clip and its grid view."""
        return self.feedback_teacher.feedback(self.step(query, clip), rng)


def is_pixel(spec: str) -> bool:
    """Whether a teacher spec names the pixel teacher ("pixel" or "pixel:...")."""
    return spec.strip().partition(":")[0] == "pixel"


def _feedback_spec(inner: str) -> bool:
    """Whether the inner spec also names a feedback teacher ("mistake:EPS", "scripted:..")."""
    return inner.partition(":")[0] in ("mistake", "scripted")
