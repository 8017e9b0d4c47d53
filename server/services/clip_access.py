"""Who may read which clip, and its bytes: manifests, state clips, MP4s (made on demand).

A manifest is public and immutable (it is the task's scene, named by its hash). A clip
is read through the session it belongs to: the participant's own (their token), or a
researcher's who owns the study; only clips of queries shown to that participant.
"""

from __future__ import annotations

import asyncio
import functools
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from sqlalchemy.orm import Session

from server.models import Clip, ClipBlob, Query, StudySession
from server.security import clip_path
from server.settings import Settings
from server.statuses import SHOWN, ClipFormat


class ClipNotFound(LookupError):
    """The clip does not exist for this reader (never says whether it exists elsewhere)."""


@functools.cache
def _manifests() -> dict[str, bytes]:
    from core.render.manifest import task_manifest
    from core.tasks import TASKS

    return dict(task_manifest(task) for task in TASKS)


def manifest_digest(task: str) -> str:
    from core.render.manifest import manifest_digest as digest

    return digest(task)


def manifest_url(task: str) -> str:
    return f"/api/v1/scenes/{manifest_digest(task)}.json"


def manifest_bytes(digest: str) -> bytes | None:
    """The canonical JSON of the task manifest named `digest`, or None."""
    return _manifests().get(digest)


def session_clip(db: Session, session: StudySession, clip_id: str) -> Clip:
    """Clip `clip_id` of a query `session` was shown; ClipNotFound otherwise."""
    clip = db.get(Clip, clip_id)
    q = None if clip is None else db.get(Query, clip.query_id)
    if clip is None or q is None or q.session_id != session.id or q.status not in SHOWN:
        raise ClipNotFound(clip_id)
    return clip


def state_bytes(db: Session, clip: Clip) -> bytes:
    """A state clip's bytes; ClipNotFound for an MP4 clip."""
    blob = db.get(ClipBlob, clip.sha256) if clip.format == ClipFormat.STATE else None
    if blob is None:
        raise ClipNotFound(clip.id)
    return blob.data


class OnDemandVideos:
    """MP4s of state clips for browsers without WebGL2, made when first asked for and kept
    in the clip directory. One at a time per process, on one thread of its own (a GL
    context is current on one thread), off the event loop: a rare fallback (the live
    path never renders), so one EGL context suffices."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="coachlab-mp4")
        self._renderer: object | None = None
        self._posers: dict[str, object] = {}

    async def mp4(self, key: str, data: bytes, task: str) -> Path:
        return await asyncio.wrap_future(self._thread.submit(self._mp4, key, data, task))

    def _mp4(self, key: str, data: bytes, task: str) -> Path:
        from core.clips import worker_renderer
        from core.render.renderer import ClipRenderer
        from core.render.state_video import StatePoser, state_clip_video

        if self._renderer is None:
            s = self.settings
            self._renderer = worker_renderer(s.clip_root, s.render_width, s.render_height)
        renderer = self._renderer
        assert isinstance(renderer, ClipRenderer)
        poser = self._posers.get(task)
        if poser is None:
            poser = self._posers[task] = StatePoser(task)
        assert isinstance(poser, StatePoser)
        return state_clip_video(data, key, renderer, poser).path


def video_path(db: Session, clip: Clip, videos: OnDemandVideos) -> Path:
    """The MP4 file of an MP4 clip (a state clip's is `OnDemandVideos.mp4`)."""
    path = clip_path(videos.settings.clip_root, clip.sha256)
    if clip.format == ClipFormat.STATE or path is None or not path.is_file():
        raise ClipNotFound(clip.id)
    return path


def task_of(db: Session, clip: Clip) -> str:
    q = db.get(Query, clip.query_id)
    session = None if q is None else db.get(StudySession, q.session_id)
    if session is None:
        raise ClipNotFound(clip.id)
    return session.study.task
