"""The first answer after a server start is applied at once: the workers load their models
(SI checkpoint, torch, the update's code path) when they start, not on the first job."""

from __future__ import annotations

import json
import time
import uuid
from datetime import datetime
from pathlib import Path

from tests.support.harness import serve_subprocess

FIRST_UPDATE_S = 0.5
"""From the answer's arrival to its update being applied (the issue: 2.5-5 s cold)."""


def _seconds(a: object, b: object) -> float:
    assert isinstance(a, str) and isinstance(b, str)
    return (datetime.fromisoformat(b) - datetime.fromisoformat(a)).total_seconds()


def test_first_preference_answer_after_start_is_applied_at_once(quick_models: Path) -> None:
    with serve_subprocess(models_dir=quick_models) as srv:
        study = srv.create_study(
            {
                "name": "first update",
                "task": "wipe",
                "mode": "preference",
                "budget": 2,
                "clip_ticks": 20,
                "true_phi": {"kind": "fixed", "value": 0.8},
                "seed": 3,
            }
        )
        with srv.client() as c:
            joined = c.post(f"/api/v1/studies/{study}/join", json={})
            joined.raise_for_status()
            session = joined.json()["session_id"]
            me = {"Authorization": f"Bearer {joined.json()['token']}"}
            deadline = time.monotonic() + 120
            while True:
                nxt = c.get("/api/v1/session/next", headers=me, params={"wait_s": 5}).json()
                if nxt["status"] == "ready":
                    break
                assert nxt["status"] == "rendering" and time.monotonic() < deadline
            q = nxt["query"]
            body = {
                "answer_id": uuid.uuid4().hex,
                "query_id": q["id"],
                "preference": {"kind": "choice", "clip_id": q["clips"][0]["id"]},
            }
            sent = time.perf_counter()
            c.post("/api/v1/session/answers", headers=me, json=body).raise_for_status()
            while c.get(f"/api/v1/sessions/{session}").json()["applied"] < 1:
                assert time.perf_counter() - sent < 30, "the answer was never applied"
                time.sleep(0.01)
            seen_s = time.perf_counter() - sent
            rows = c.get(f"/api/v1/studies/{study}/export").text.splitlines()
        (row,) = [json.loads(r) for r in rows]
        applied_s = _seconds(row["received_at"], row["applied_at"])
        print(f"first update: applied {applied_s:.3f} s after arrival ({seen_s:.3f} s seen)")
        assert applied_s < FIRST_UPDATE_S
