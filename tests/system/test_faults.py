"""kill -9 of the server and of each worker at random moments, under a load of simulated
participants; afterwards every acknowledged answer is stored exactly once, every update
applied exactly once, model versions form unbroken chains and every session completes.

`make test` runs COACHLAB_FAULT_KILLS=4 (one of each process) on SQLite; `make
test-faults` runs 12 kills on SQLite and on PostgreSQL.
"""

from __future__ import annotations

import os
import random
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.cluster import Cluster, Participants, audit, small_both_study, wait_applied
from tests.support.server import pg_database

KILLS = int(os.environ.get("COACHLAB_FAULT_KILLS", "4"))
BACKENDS = os.environ.get("COACHLAB_FAULT_BACKENDS", "sqlite").split(",")
BUDGET = 4
VICTIMS = ("server0", "render0", "coach0", "sysid0")


@pytest.fixture(params=BACKENDS)
def fault_db(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'faults.db'}"
    else:
        yield from pg_database(request.getfixturevalue("pg_server"))


def test_kill_9_under_load(tmp_path: Path, fault_db: str) -> None:
    assert len(VICTIMS) <= KILLS
    t0 = time.monotonic()
    cluster = Cluster(tmp_path, fault_db, servers=1, workers=1, lease_s=2.0).start()
    phases = {"start": time.monotonic() - t0}
    rng = random.Random(int(os.environ.get("COACHLAB_FAULT_SEED", "7")))
    killed: Counter[str] = Counter()
    stop = threading.Event()
    with cluster:
        study = cluster.create_study(small_both_study("faults", BUDGET))
        # Participants keep starting sessions until the last kill: load throughout.
        people = Participants(cluster.urls, study, n=2 + KILLS // 6, seed=3, until=stop).start()
        # Each process is killed in turn (shuffled rounds), at a random moment.
        order: list[str] = []
        while len(order) < KILLS:
            order += rng.sample(VICTIMS, len(VICTIMS))
        for name in order[:KILLS]:
            time.sleep(rng.uniform(0.3, 2.5))
            cluster.kill(name)
            killed[name] += 1
            time.sleep(rng.uniform(0.0, 0.5))
            cluster.restart(name, wait=False)  # the next kill may hit another one starting
        cluster.wait_all_up()
        stop.set()
        phases["kills"] = time.monotonic() - t0
        people.join(timeout=300)
        phases["sessions_done"] = time.monotonic() - t0
        assert cluster.factory is not None
        wait_applied(cluster.factory, timeout=180)
        phases["applied"] = time.monotonic() - t0
        counts = audit(cluster.factory, people.runs, BUDGET)
    print(f"faults on {fault_db.split(':')[0]}: kills {dict(killed)}; {counts}")
    print("phases (s):", {k: round(v, 1) for k, v in phases.items()})
    assert sum(killed.values()) == KILLS and set(killed) == set(VICTIMS)
