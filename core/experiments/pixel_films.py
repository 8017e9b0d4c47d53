"""The pixel teacher inside Alg 2 loops: clips filmed as the server films them, judged
from their MP4 bytes alone (`core.humans.pixel`). Fig 5 (`--teacher pixel`) and the
legibility experiment use it."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from core.clips import PreferenceSimulator, worker_renderer
from core.humans.base import PreferenceAnswer, PreferenceTeacher, QueryTruth
from core.humans.outcomes import ClipOutcome
from core.humans.pixel import PixelTeacher, is_pixel
from core.humans.registry import make_preference_teacher
from core.policy.controller import LowLevelController
from core.render.filmer import mp4_bytes
from core.types import Task

SERVER_SIZE = (320, 240)
"""The render workers' clip size (the server's default)."""


@contextmanager
def server_films(controller: LowLevelController) -> Iterator[PreferenceSimulator]:
    """A `PreferenceSimulator` on the render worker's renderer, in a throwaway clip dir."""
    with (
        tempfile.TemporaryDirectory(prefix="coachlab-legibility-") as tmp,
        worker_renderer(tmp, *SERVER_SIZE) as renderer,
    ):
        yield PreferenceSimulator(renderer, lambda _task: controller)


@dataclass
class FilmingPixelTeacher:
    """A `PreferenceTeacher` for Alg 2 loops: it films the query's clips as the server
    does (the world and candidates come from the query's truth, as the server knows
    them) and hands only their MP4 bytes to the pixel teacher, which answers."""

    films: PreferenceSimulator
    judge: PixelTeacher
    needs_clips: ClassVar[bool] = False

    def prefer(
        self,
        outcomes: Sequence[ClipOutcome],
        rng: np.random.Generator,
        truth: QueryTruth | None = None,
    ) -> PreferenceAnswer:
        if truth is None:
            raise ValueError("filming a query needs its candidates and world")
        seed = int(rng.integers(2**31 - 1))
        clips = [
            mp4_bytes(self.films.film(self.judge.task, truth.true_phi, c, seed).clip)
            for c in truth.candidates
        ]
        query = {"kind": "preference", "clips": [{"position": i} for i in range(len(clips))]}
        return self.judge.prefer(query, clips, rng)


def preference_teacher_for(
    spec: str, task: Task, controller: LowLevelController, stack: ExitStack
) -> PreferenceTeacher:
    """The teacher a spec names; a pixel one films with `controller` until `stack` closes."""
    if not is_pixel(spec):
        return make_preference_teacher(spec)
    films = stack.enter_context(server_films(controller))
    return FilmingPixelTeacher(films, PixelTeacher(task, spec))
