"""What a render worker keeps alive: its clips are 10 fps and play in real time."""

from __future__ import annotations

from pathlib import Path

from core.clips import FeedbackGrid, FeedbackSimulator, PreferenceSimulator, worker_renderer
from core.clips.feedback import HOLD_S, WALL_BUMP_S
from core.policy.controller import ExpertController


def test_server_clips_are_10_fps_and_real_time(tmp_path: Path) -> None:
    with worker_renderer(tmp_path, 320, 240) as r:
        assert r.fps == 10 and r.tick_stride() == 2 and not r.textures
        pref = PreferenceSimulator(r, lambda task: ExpertController())
        filmed = pref.film("wipe", 0.81, 0.8, 0, max_ticks=40)
        assert filmed.run.ticks == 40
        # The start + every second of 40 ticks (the 40th is the last): 2 s at 10 fps.
        assert (filmed.clip.n_frames, filmed.clip.fps) == (21, 10)
        assert filmed.clip.duration_s == 2.1
        fb = FeedbackSimulator(r, ExpertController())
        grid = FeedbackGrid(2, 2, 4)
        state = fb.initial_state(grid, 0)
        # From the corner start cell of a 2x2 grid two moves bump a wall, two slide.
        steps = [fb.render_branch(grid, state, m) for m in range(4)]
        bumps = [b for b in steps if b.row["wall_bump"]]
        slides = [b for b in steps if not b.row["wall_bump"]]
        assert round(WALL_BUMP_S * r.fps) == 5  # half a second, still
        assert len(bumps) == 2 and all(b.clip.n_frames == 5 for b in bumps)
        # Slides now end holding their last frame for HOLD_S = 0.3 s (3 frames at 10 fps)
        # so the arrival reads before the video stops. Here (the expert, seed 0) the slide
        # UP takes 23 ticks: 1 + 12 + 3 = 16 frames; LEFT takes 35: 1 + 18 + 3 = 22.
        hold = round(HOLD_S * r.fps)
        assert hold == 3 and len(slides) == 2
        for b in slides:
            ticks = int(b.row["ticks"])  # real time, and the last tick always shown
            assert ticks > 2 and b.clip.n_frames == 1 + (ticks + 1) // 2 + hold, (
                ticks,
                b.clip.n_frames,
            )
