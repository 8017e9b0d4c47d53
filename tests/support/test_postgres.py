"""The PostgreSQL test server helper starts a real server that answers SQL."""

from __future__ import annotations

import os

import pytest
import sqlalchemy as sa

from tests.support.postgres import PostgresServer, find_pg_bin


@pytest.mark.skipif(
    find_pg_bin() is None and not os.environ.get("CI"),
    reason="PostgreSQL is not installed (`.ci/run` installs it)",
)
def test_real_postgres_server_round_trip() -> None:
    pg = PostgresServer().start()
    try:
        engine = sa.create_engine(pg.url)
        with engine.begin() as conn:
            conn.execute(sa.text("create table t (id serial primary key, v int)"))
            conn.execute(sa.text("insert into t (v) values (1), (2)"))
        with engine.connect() as conn:
            version = conn.execute(sa.text("show server_version")).scalar()
            total = conn.execute(sa.text("select sum(v) from t")).scalar()
        engine.dispose()
    finally:
        pg.stop()
    assert str(version).startswith("15")
    assert total == 3
