"""Restoring a snapshot (decoded once, then reused) continues the simulation exactly."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from core.clips import FeedbackGrid, FeedbackSimulator, restore, snapshot, worker_renderer
from core.policy.controller import ExpertController


def test_restored_branches_repeat_exactly(tmp_path: Path) -> None:
    with worker_renderer(tmp_path, 160, 120) as r:
        fb = FeedbackSimulator(r, ExpertController())
        grid = FeedbackGrid(3, 3, 9)
        state = fb.initial_state(grid, 0)
        first = fb.render_branch(grid, state, 0)
        other = fb.render_branch(grid, state, 2)  # the live env moved elsewhere meanwhile
        again = fb.render_branch(grid, state, 0)  # same start, from the decoded cache
        assert first.post_state == again.post_state != other.post_state
        # (step_index counts the live env's steps, which a snapshot does not carry)
        drop = {"step_index"}
        assert {k: v for k, v in first.row.items() if k not in drop} == {
            k: v for k, v in again.row.items() if k not in drop
        }
        assert first.clip.n_frames == again.clip.n_frames
        # The same frames too (content-addressed names): the goal marker and every other
        # visual of the restored state, not what the other branch left behind.
        assert first.clip.key == again.clip.key != other.clip.key
        # Restoring a post-state and snapshotting it again round-trips byte for byte.
        aenv = fb.env_for(grid)
        restore(aenv, first.post_state)
        assert snapshot(aenv) == first.post_state
        restore(aenv, first.post_state)  # a cached decode is never written through
        np.testing.assert_array_equal(aenv.obs, np.load(io.BytesIO(first.post_state))["obs"])
