"""Migration 0003 on a store with jobs in it: a job that failed for good before it gets one
more round (a store that met a passing fault heals on upgrade); join keys are unique
within a study; down and up again."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import create_engine
from sqlalchemy.exc import IntegrityError

from server.bootstrap import alembic_config, migrate
from server.db import make_engine, make_session_factory, transaction
from server.services import jobs
from server.settings import Settings
from tests.support.migration_rows import add_session, add_study, down_and_up, run


def test_jobs_failed_before_0003_get_one_more_round(settings: Settings) -> None:
    command.upgrade(alembic_config(settings), "0002")
    engine = create_engine(settings.database_url)
    with engine.begin() as conn:
        add_study(conn)
        add_session(conn, "s1")
        for key, status in (("pref:q1:0", "failed"), ("pref:q1:1", "done")):
            run(
                conn,
                "INSERT INTO jobs (kind, session_id, dedupe_key, status, payload, attempts, "
                "error, created_at) VALUES ('probe', 's1', :k, :st, '{}', 3, 'OSError', :now)",
                k=key,
                st=status,
            )
    engine.dispose()

    migrate(settings)

    engine = make_engine(settings)
    factory = make_session_factory(engine)
    with engine.connect() as conn:
        got = dict(tuple(r) for r in run(conn, "SELECT dedupe_key, retry_at FROM jobs ORDER BY id"))
    assert got["pref:q1:0"] is not None and got["pref:q1:1"] is None
    with transaction(factory) as db:
        job = jobs.claim(db, "probe", "w", 60.0)
        assert job is not None and job.dedupe_key == "pref:q1:0" and job.attempts == 4
        assert jobs.claim(db, "probe", "w", 60.0) is None
    with engine.begin() as conn:  # join keys: NULL for many, a key once per study
        add_session(conn, "s2")
        run(conn, "UPDATE sessions SET join_key_hash = 'k' WHERE id = 's1'")
    with pytest.raises(IntegrityError), engine.begin() as conn:
        run(conn, "UPDATE sessions SET join_key_hash = 'k' WHERE id = 's2'")
    engine.dispose()


def test_0003_downgrades_and_upgrades_again(settings: Settings) -> None:
    down_and_up(settings, "0002", "0003_retry_join")
