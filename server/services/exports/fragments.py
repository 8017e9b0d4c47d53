"""What the clips table adds to each clip row: the trajectory fragment behind it and the
fields that re-render it (`core.clips`: same task, φ values, seed, ticks, controller,
camera, fps and size give the same clip).

A preference query keeps its clips' slices as one npy array (`Query.slices`, the
windows of h = HISTORY consecutive (state, action) pairs of each clip, clip after clip).
Consecutive windows of one clip overlap in h - 1 pairs; where they stop overlapping a
new clip starts. Each clip's pairs are rebuilt from its windows: `observations` (T, S)
are the slice state (the task's slice fields), `actions` (T, 3) the 20 Hz commands.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pyarrow as pa

from core.render.camera import DEFAULT_CAMERA
from core.sysid.slices import HISTORY, state_dim
from core.tasks import task_spec
from core.types import FloatArray
from server.models import Query, StudySession
from server.payloads import PreferencePayload, PreferenceTruth
from server.services.blobs import npy_load
from server.services.studies import study_config
from server.statuses import QueryKind

MATRIX = pa.list_(pa.list_(pa.float64()))
CLIP_EXTRAS = pa.schema(
    [
        pa.field("query_kind", pa.string()),
        pa.field("task", pa.string()),
        pa.field("true_phi", pa.float64()),
        pa.field("candidate", pa.float64()),
        pa.field("session_seed", pa.int64()),
        pa.field("clip_seed", pa.int64()),
        pa.field("clip_ticks", pa.int64()),
        pa.field("controller", pa.string()),
        pa.field("camera", pa.string()),
        pa.field("outcome", pa.string()),
        pa.field("observations", MATRIX),
        pa.field("actions", MATRIX),
    ]
)
"""Columns the clips table has beyond the store's."""


def split_windows(slices: FloatArray, pair: int, h: int = HISTORY) -> list[FloatArray]:
    """The runs of consecutive windows in `slices` (one per clip, in clip order)."""
    if slices.shape[0] == 0:
        return []
    runs, start = [], 0
    for i in range(1, slices.shape[0]):
        if h == 1 or not np.array_equal(slices[i, :-pair], slices[i - 1, pair:]):
            runs.append(slices[start:i])
            start = i
    runs.append(slices[start:])
    return runs


def pairs_of(windows: FloatArray, pair: int, h: int = HISTORY) -> FloatArray:
    """The (state, action) pairs a run of windows was cut from: (T, pair)."""
    first = windows[0].reshape(h, pair)
    return np.vstack([first, windows[1:, -pair:]])


def clip_extras(s: StudySession, q: Query) -> dict[str, dict[str, Any]]:
    """clip id -> the CLIP_EXTRAS columns of each clip of `q` (a session's query)."""
    task = study_config(s.study).task
    base: dict[str, Any] = {
        "query_kind": q.kind,
        "task": task,
        "true_phi": s.true_phi,
        "session_seed": s.seed,
        "controller": s.controller,
        "camera": DEFAULT_CAMERA,
    }
    if q.kind != QueryKind.PREFERENCE:
        return {c.id: {**dict.fromkeys(CLIP_EXTRAS.names), **base} for c in q.clips}
    payload = PreferencePayload.model_validate(q.payload)
    truths = PreferenceTruth.model_validate(q.truth).clips or []
    fragments = _fragments(task, q, len(q.clips))
    out = {}
    for i, c in enumerate(q.clips):
        truth = truths[i] if i < len(truths) else None
        obs, acts = fragments[i] if fragments else (None, None)
        out[c.id] = {
            **base,
            "camera": task_spec(task).camera,
            "candidate": truth.candidate if truth else None,
            "clip_seed": payload.clip_seed,
            "clip_ticks": payload.clip_ticks,
            "outcome": json.dumps(truth.outcome) if truth else None,
            "observations": obs,
            "actions": acts,
        }
    return out


def _fragments(task: str, q: Query, n: int) -> list[tuple[list[Any], list[Any]]] | None:
    """Each clip's (observations, actions) as lists, or None when the windows do not split
    into exactly `n` clips (a clip shorter than h leaves no window)."""
    if q.slices is None:
        return None
    s = state_dim(task)
    pair = s + 3
    runs = split_windows(npy_load(q.slices), pair)
    if len(runs) != n:
        return None
    out = []
    for run in runs:
        pairs = pairs_of(run, pair)
        out.append((pairs[:, :s].tolist(), pairs[:, s:].tolist()))
    return out
