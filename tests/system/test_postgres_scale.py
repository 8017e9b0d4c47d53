"""Two `coachlab serve` processes and two workers of each kind on one PostgreSQL database:
jobs are claimed with FOR UPDATE SKIP LOCKED, spread over both workers, applied once."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.cluster import Cluster, Participants, audit, small_both_study, wait_applied
from tests.support.postgres import PostgresServer
from tests.support.server import pg_database

BUDGET = 4


@pytest.fixture
def pg_url(pg_server: PostgresServer) -> Iterator[str]:
    yield from pg_database(pg_server)


def test_two_servers_two_workers_each_on_one_postgres(tmp_path: Path, pg_url: str) -> None:
    with Cluster(tmp_path, pg_url, servers=2, workers=2).start() as cluster:
        study = cluster.create_study(small_both_study("scale", BUDGET))
        people = Participants(cluster.urls, study, n=4, seed=1).start()
        people.join(timeout=240)
        assert cluster.factory is not None
        wait_applied(cluster.factory)
        counts = audit(cluster.factory, people.runs, BUDGET)
    print("postgres scale:", counts)
    assert counts["answers"] == 4 * BUDGET
    # Both workers of each kind took jobs (claims never collided: every update applied once).
    assert counts["claimers_render"] == 2 and counts["claimers_coach"] == 2
    assert counts["claimers_sysid"] == 2
