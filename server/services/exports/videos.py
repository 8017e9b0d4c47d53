"""A study's clips as files: each clip's MP4 (a state clip's made from its poses with EGL,
as the participant's page drew it) and, for state clips, their bytes and scene manifest.

`coachlab export --videos` writes them under `<out>/clips/`: `<clip id>.mp4` for every
clip, `<clip id>.state` for state clips, and `scenes/<digest>.json` for their manifests,
so an export replays without a server (the replay viewer, or `core.render.state_video`).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.models import Clip, ClipBlob, Query, StudySession
from server.security import clip_path
from server.services.clip_access import manifest_bytes, manifest_digest
from server.settings import Settings
from server.statuses import SHOWN, ClipFormat


def _study_clips(db: Session, study_id: str) -> list[tuple[Clip, str]]:
    rows = db.execute(
        select(Clip, StudySession)
        .join(Query, Query.id == Clip.query_id)
        .join(StudySession, StudySession.id == Query.session_id)
        .where(StudySession.study_id == study_id, Query.status.in_(SHOWN))
        .order_by(StudySession.id, Query.seq, Clip.position)
    ).all()
    return [(clip, s.study.task) for clip, s in rows]


def write_videos(
    factory: sessionmaker[Session],
    settings: Settings,
    study_id: str,
    out: Path,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, int]:
    """Write the study's clips under `out/clips`; returns how many files of each kind."""
    from core.clips import worker_renderer
    from core.render.state_video import StatePoser, state_clip_video

    folder = out / "clips"
    (folder / "scenes").mkdir(parents=True, exist_ok=True)
    with factory() as db:
        clips = _study_clips(db, study_id)
        blobs = {
            b.sha256: b.data
            for b in db.scalars(
                select(ClipBlob).where(
                    ClipBlob.sha256.in_([c.sha256 for c, _ in clips if c.format == "state"])
                )
            )
        }
    counts = {"mp4": 0, "state": 0, "scenes": 0}
    renderer = worker_renderer(settings.clip_root, settings.render_width, settings.render_height)
    posers: dict[str, StatePoser] = {}
    try:
        for i, (clip, task) in enumerate(clips):
            target = folder / f"{clip.id}.mp4"
            if clip.format == ClipFormat.STATE:
                data = blobs[clip.sha256]
                (folder / f"{clip.id}.state").write_bytes(data)
                counts["state"] += 1
                scene = folder / "scenes" / f"{manifest_digest(task)}.json"
                if not scene.exists():
                    scene.write_bytes(manifest_bytes(manifest_digest(task)) or b"")
                    counts["scenes"] += 1
                poser = posers.get(task) or posers.setdefault(task, StatePoser(task))
                shutil.copyfile(state_clip_video(data, clip.sha256, renderer, poser).path, target)
            else:
                src = clip_path(settings.clip_root, clip.sha256)
                if src is None or not src.is_file():
                    continue
                shutil.copyfile(src, target)
            counts["mp4"] += 1
            if progress is not None:
                progress(i + 1, len(clips))
    finally:
        renderer.close()
    return counts
