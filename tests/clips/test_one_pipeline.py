"""One clip pipeline: the experiments, the benchmarks and the server produce identical
clip outcomes for the same (task, true φ, candidate, start state, seed).

Each path below is the one its caller runs:
(a) the experiments (Fig 4b, Fig 5): `PreferenceSession.run_clips` of core.sysid.finetune;
(b) the server's render worker: `PreferenceSimulator.film` with the worker's renderer,
    whose outcome the server stores as `to_dict()` JSON and the simulated participant
    reads back with `ClipOutcome.from_dict`, and whose slices it stores as npy bytes;
(c) the render benchmark: `bench.render_clips.preference_query` (`bench/render.py`'s
    CPU figures film through (b), `PreferenceSimulator.film`).
All three call `run_preference_clip`; (a) runs without a camera, (b) and (c) film,
so equality also shows that filming never changes what happens in a clip.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import core.sysid.finetune as finetune
from bench.render_clips import preference_query
from core.clips import (
    PreferenceCamera,
    PreferenceRun,
    PreferenceSimulator,
    run_preference_clip,
    worker_renderer,
)
from core.humans.outcomes import ClipOutcome
from core.policy.controller import ExpertController
from core.render.renderer import ClipRenderer
from core.sysid.finetune import FinetuneConfig, PreferenceSession
from core.sysid.models import SIModel
from core.sysid.slices import HISTORY, rollout_slices, run_slices, slice_dim
from core.tasks import candidates_for, make_env
from core.types import Task
from server.services.blobs import npy_bytes, npy_load

TICKS: dict[Task, int] = {"wipe": 30, "push": 60}
"""Short clips, so the whole comparison runs in seconds."""
CASES: dict[Task, list[tuple[float, int, int]]] = {
    # (true φ, candidate index into Φ, seed)
    "wipe": [(0.81, 2, 0), (0.84, 5, 7), (0.77, 10, 3)],  # believed 0.78, 0.81, 0.86
    "push": [(0.5, 1, 1), (0.3, 8, 4), (0.9, 4, 2)],  # believed 0.2, 0.9, 0.5 kg
}


@pytest.fixture(scope="module")
def worker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ClipRenderer]:
    """The render worker's renderer, in its own clip folder."""
    r = worker_renderer(tmp_path_factory.mktemp("one-pipeline"), 160, 120)
    yield r
    r.close()


def experiments_path(
    task: Task, cases: list[tuple[float, int, int]], monkeypatch: pytest.MonkeyPatch
) -> list[PreferenceRun]:
    """(a) Each case as a one-clip `run_clips` of a session, its runs recorded on the way.

    One env throughout, with a slice rollout before each session, as Fig 4b runs them."""
    runs: list[PreferenceRun] = []
    real = finetune.run_preference_clip

    def recording(*args: Any, **kwargs: Any) -> PreferenceRun:
        run = real(*args, **kwargs)
        runs.append(run)
        return run

    monkeypatch.setattr(finetune, "run_preference_clip", recording)
    env, expert, phis = make_env(task), ExpertController(), candidates_for(task)
    prior = float(phis.values[len(phis) // 2])
    try:
        for true_phi, index, seed in cases:
            slices = rollout_slices(env, expert, true_phi, prior, seed=9, ticks=20)
            assert slices.shape[1] == slice_dim(task)
            session = PreferenceSession(
                SIModel(slice_dim(task), len(phis), hidden=(8,)),
                phis,
                env,
                expert,
                true_phi,
                slices,
                FinetuneConfig(clip_ticks=TICKS[task]),
            )
            [outcome] = session.run_clips([index], seed)
            assert outcome is runs[-1].outcome
    finally:
        env.close()
        monkeypatch.undo()
    assert len(runs) == len(cases)
    return runs


def stored(outcome: ClipOutcome, slices: np.ndarray) -> tuple[ClipOutcome, np.ndarray]:
    """What the server keeps of a clip and what its readers get back: the outcome as JSON
    (a query's `truth`), the slices as base64 npy bytes (a part) and then npy bytes."""
    part = json.loads(
        json.dumps(
            {
                "outcome": outcome.to_dict(),
                "slices": base64.b64encode(npy_bytes(slices)).decode(),
            }
        )
    )
    back = npy_load(npy_bytes(npy_load(base64.b64decode(part["slices"]))))
    return ClipOutcome.from_dict(part["outcome"]), back


@pytest.mark.parametrize("task", ["wipe", "push"])
def test_experiments_benchmarks_and_server_give_identical_clips(
    task: Task, worker: ClipRenderer, monkeypatch: pytest.MonkeyPatch
) -> None:
    cases = CASES[task]
    phis = candidates_for(task)
    # What the server stores as a study's candidates (server.services.studies).
    values = [float(v) for v in phis.values]
    ticks = TICKS[task]
    experiments = experiments_path(task, cases, monkeypatch)
    server = PreferenceSimulator(worker, lambda t: ExpertController())
    bench_env = make_env(task)
    try:
        for (true_phi, index, seed), a in zip(cases, experiments, strict=True):
            candidate = values[index]
            b = server.film(task, true_phi, candidate, seed, max_ticks=ticks)
            [(c_clip, c)] = preference_query(
                worker, bench_env, ExpertController(), true_phi, [candidate], seed, ticks
            )
            case = (task, true_phi, candidate, seed)
            assert a.candidate == b.run.candidate == c.candidate == candidate, case
            # The same clip: dataclass equality, frame_scores to the last bit.
            assert a.outcome == b.run.outcome == c.outcome, case
            assert a.outcome.frame_scores is not None
            assert len(a.outcome.frame_scores) == a.ticks <= ticks
            for run in (b.run, c):
                np.testing.assert_array_equal(run.observations, a.observations)
                np.testing.assert_array_equal(run.actions, a.actions)
            # SI's input from the clip: the server stores it; the experiments' slices of
            # the same clip are identical.
            slices = run_slices(task, b.run.observations, b.run.actions)
            np.testing.assert_array_equal(slices, run_slices(task, a.observations, a.actions))
            assert slices.shape == (a.ticks - HISTORY + 1, slice_dim(task))
            # The stored form round-trips exactly: what the simulated participant judges is
            # what the clip showed.
            assert ClipOutcome.from_dict(b.run.outcome.to_dict()) == b.run.outcome
            outcome, back = stored(b.run.outcome, slices)
            assert outcome == a.outcome
            np.testing.assert_array_equal(back, slices)
            # Both filmed paths made the same video: 10 fps, the start and every second tick.
            assert b.clip.n_frames == c_clip.n_frames == 1 + (a.ticks + 1) // 2
    finally:
        bench_env.close()


@pytest.mark.parametrize("task", ["wipe", "push"])
def test_filming_does_not_change_the_physics(task: Task, tmp_path: Path) -> None:
    env, expert = make_env(task), ExpertController()
    true_phi, index, seed = CASES[task][0]
    candidate = float(candidates_for(task).values[index])
    try:
        plain = run_preference_clip(env, expert, true_phi, candidate, seed, max_ticks=TICKS[task])
        # A 20 fps camera renders on every tick: the most it could disturb.
        with ClipRenderer(tmp_path) as r, r.writer() as writer:
            filmed = run_preference_clip(
                env,
                expert,
                true_phi,
                candidate,
                seed,
                on_tick=PreferenceCamera(r, writer),
                max_ticks=TICKS[task],
            )
            clip = writer.finish()
    finally:
        env.close()
    assert clip.n_frames == filmed.ticks + 1
    assert filmed.outcome == plain.outcome
    np.testing.assert_array_equal(filmed.observations, plain.observations)
    np.testing.assert_array_equal(filmed.actions, plain.actions)
