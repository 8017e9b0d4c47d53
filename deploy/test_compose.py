"""The compose stack, for real: build the images, bring the stack up, run a study through
it, restart it, scale it, and check that nothing was lost, doubled or done twice.

`make test-compose` runs it (with the checkout's virtualenv: `coachlab simulate` drives
the sessions from the host). Everything stays on 127.0.0.1 (docker-compose.host.yml) and
nothing is pulled from an image registry: the base image is Debian bookworm made by
debootstrap and imported once (kept as coachlab-base:bookworm), PostgreSQL is Debian's
postgresql-15 on it (deploy/postgres/), and pip installs from deploy/wheelhouse/
(deploy/wheelhouse.sh, with the host's pip configuration). Docker's build cache keeps a
rerun fast.

Where no Docker engine answers, it starts one (`dockerd --bridge=none --iptables=false`,
root only) and stops it at the end; where the kernel refuses to run one it prints a
`SKIPPED: ...` line and exits 0.

Environment: COMPOSE (the compose command, default `docker compose` if it works, else
`docker-compose`), DEBIAN_MIRROR (for debootstrap), COACHLAB_COMPOSE_KEEP=1 (leave the
stack up at the end, for a look).
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
WORK = REPO / "build" / "compose"
"""Logs, the env file, exports (gitignored)."""
BASE_IMAGE = "coachlab-base:bookworm"
PG_IMAGE = "coachlab-postgres:15"
IMAGE = "coachlab:compose-test"
PROJECT = "coachlab-compose-test"
MIRROR = os.environ.get("DEBIAN_MIRROR", "http://deb.debian.org/debian")
BIN = Path(sys.executable).parent
"""The virtualenv whose `coachlab` drives the sessions (the checkout's)."""

PREFERENCE_STUDY = {
    "name": "compose test: preferences",
    "task": "wipe",
    "mode": "preference",
    "budget": 3,
    "clip_ticks": 10,
    "true_phi": {"kind": "fixed", "value": 0.84},
    "sampling": "uniform",
}
FEEDBACK_STUDY = {
    "name": "compose test: feedback",
    "task": "wipe",
    "mode": "feedback",
    "grid_rows": 2,
    "grid_cols": 2,
    "episode_steps": 4,
    "budget": 3,
    "coach_alpha": 1.0,
}


class Skip(Exception):
    """No Docker engine can run here (the kernel refused it)."""


def log(msg: str) -> None:
    print(f"[compose-test {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run(
    cmd: list[str],
    *,
    check: bool = True,
    capture: bool = False,
    logfile: Path | None = None,
    timeout: float | None = None,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    """Run `cmd`; its output to `logfile` (appended) or captured; on failure show the tail."""
    if logfile is not None:
        with logfile.open("a") as f:
            f.write(f"\n$ {shlex.join(cmd)}\n")
            f.flush()
            p = subprocess.run(
                cmd, stdout=f, stderr=subprocess.STDOUT, text=True, timeout=timeout, env=env
            )
        if check and p.returncode != 0:
            tail = logfile.read_text().splitlines()[-40:]
            raise SystemExit(
                f"failed ({p.returncode}): {shlex.join(cmd)}\n"
                + "\n".join(tail)
                + f"\n(full log: {logfile.relative_to(REPO)})"
            )
        return p
    p = subprocess.run(cmd, capture_output=capture, text=True, timeout=timeout, env=env)
    if check and p.returncode != 0:
        out = (p.stdout or "") + (p.stderr or "") if capture else ""
        raise SystemExit(f"failed ({p.returncode}): {shlex.join(cmd)}\n{out[-4000:]}")
    return p


# -- the engine ---------------------------------------------------------------------------


def engine_up() -> bool:
    return subprocess.run(["docker", "info"], capture_output=True).returncode == 0


def start_engine() -> subprocess.Popen[bytes] | None:
    """None if an engine answers already; else the dockerd started here (Skip if the
    kernel will not run one)."""
    if engine_up():
        return None
    dockerd = shutil.which("dockerd")
    if dockerd is None:
        raise SystemExit(
            "no Docker engine answers and dockerd is not installed "
            "(apt-get install docker.io docker-compose debootstrap)"
        )
    if os.geteuid() != 0:
        raise SystemExit("no Docker engine answers; starting one (dockerd) needs root")
    logf = WORK / "dockerd.log"
    log(f"starting dockerd --bridge=none --iptables=false (log {logf.relative_to(REPO)})")
    with logf.open("ab") as f:
        proc = subprocess.Popen(
            [dockerd, "--bridge=none", "--iptables=false"],
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if engine_up():
            return proc
        if proc.poll() is not None:
            break
        time.sleep(0.5)
    if proc.poll() is None:
        proc.terminate()
        proc.wait(30)
    tail = [ln for ln in logf.read_text(errors="replace").splitlines() if ln.strip()][-3:]
    raise Skip("the kernel refused to start a Docker engine: " + " | ".join(tail))


def stop_engine(proc: subprocess.Popen[bytes] | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def compose_cmd() -> list[str]:
    if os.environ.get("COMPOSE"):
        return shlex.split(os.environ["COMPOSE"])
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    raise SystemExit("neither `docker compose` nor docker-compose is installed")


# -- images -------------------------------------------------------------------------------


def image_exists(tag: str) -> bool:
    return subprocess.run(["docker", "image", "inspect", tag], capture_output=True).returncode == 0


def ensure_base_image() -> str:
    if image_exists(BASE_IMAGE):
        return "cached"
    if shutil.which("debootstrap") is None:
        raise SystemExit("debootstrap is not installed (apt-get install debootstrap)")
    logf = WORK / "debootstrap.log"
    root = Path(tempfile.mkdtemp(prefix="rootfs-", dir=WORK))
    try:
        log(f"debootstrap bookworm from {MIRROR} (log {logf.relative_to(REPO)})")
        run(["debootstrap", "--variant=minbase", "bookworm", str(root), MIRROR], logfile=logf)
        tar = subprocess.Popen(["tar", "-C", str(root), "-c", "."], stdout=subprocess.PIPE)
        imp = subprocess.run(
            [
                "docker",
                "import",
                "-c",
                "ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
                "-c",
                'CMD ["bash"]',
                "-",
                BASE_IMAGE,
            ],
            stdin=tar.stdout,
            capture_output=True,
            text=True,
        )
        assert tar.stdout is not None
        tar.stdout.close()
        if tar.wait() != 0 or imp.returncode != 0:
            raise SystemExit(f"docker import of the debootstrap tree failed: {imp.stderr}")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return "built"


def build_images() -> dict[str, float]:
    times = {}
    t = time.monotonic()
    run([str(REPO / "deploy" / "wheelhouse.sh"), sys.executable], logfile=WORK / "wheelhouse.log")
    times["wheelhouse"] = time.monotonic() - t
    common = ["docker", "build", "--network", "host", "--build-arg", f"BASE_IMAGE={BASE_IMAGE}"]
    t = time.monotonic()
    run(
        [*common, "-t", PG_IMAGE, str(REPO / "deploy" / "postgres")],
        logfile=WORK / "build-postgres.log",
    )
    times["postgres image"] = time.monotonic() - t
    t = time.monotonic()
    run(
        [*common, "--build-arg", "PIP_SOURCE=wheelhouse", "-t", IMAGE, str(REPO)],
        logfile=WORK / "build-coachlab.log",
    )
    times["coachlab image"] = time.monotonic() - t
    return times


# -- the stack ----------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Stack:
    def __init__(self, compose: list[str]) -> None:
        self.env_file = WORK / "test.env"
        self.api_port = free_port()
        self.pg_port = free_port()
        self.token = secrets.token_urlsafe(32)
        self.pg_password = secrets.token_hex(16)
        self.write_env(web_concurrency=1)
        files = ["docker-compose.yml", "docker-compose.host.yml", "deploy/compose.test.yml"]
        self.compose = [*compose, "--env-file", str(self.env_file), "-p", PROJECT]
        for f in files:
            self.compose += ["-f", str(REPO / f)]
        self.url = f"http://127.0.0.1:{self.api_port}"
        self.logfile = WORK / "compose.log"

    def write_env(self, web_concurrency: int) -> None:
        self.env_file.write_text(
            f"POSTGRES_PASSWORD={self.pg_password}\n"
            f"COACHLAB_RESEARCHER_TOKEN={self.token}\n"
            f"COACHLAB_IMAGE={IMAGE}\n"
            f"COACHLAB_POSTGRES_IMAGE={PG_IMAGE}\n"
            f"COACHLAB_PORT={self.api_port}\n"
            f"COACHLAB_PG_PORT={self.pg_port}\n"
            f"COACHLAB_WEB_CONCURRENCY={web_concurrency}\n"
        )
        self.env_file.chmod(0o600)

    def __call__(self, *args: str, check: bool = True, capture: bool = False) -> str:
        if capture:
            return run([*self.compose, *args], check=check, capture=True).stdout
        run([*self.compose, *args], check=check, logfile=self.logfile)
        return ""

    def containers(self, service: str) -> list[str]:
        return self("ps", "-q", service, capture=True).split()

    def up(self, *args: str, timeout: float = 1200) -> float:
        """`up -d`, then wait until the server container reports healthy and every
        service runs: the seconds that took (`up` itself included: 1.29 waits for the
        services' health before it starts their dependants)."""
        t0 = time.monotonic()
        self("up", "-d", "--no-build", *args)
        while True:
            ids = self.containers("server")
            fmt = "{{.State.Status}} {{.State.Health.Status}}"
            state = (
                run(
                    ["docker", "inspect", "-f", fmt, *ids], capture=True, check=False
                ).stdout.split()
                if ids
                else []
            )
            if state == ["running", "healthy"]:
                break
            if "exited" in state or time.monotonic() - t0 > timeout:
                logs = self("logs", "--tail", "60", "server", capture=True, check=False)
                raise SystemExit(f"the server did not become healthy ({state}):\n{logs}")
            time.sleep(2)
        for svc in ("postgres", "worker-render", "worker-coach", "worker-sysid"):
            ids = self.containers(svc)
            states = (
                run(
                    ["docker", "inspect", "-f", "{{.State.Status}}", *ids], capture=True
                ).stdout.split()
                if ids
                else []
            )
            if not states or set(states) != {"running"}:
                raise SystemExit(f"{svc} is not running: {states}")
        return time.monotonic() - t0

    def save_logs(self, tag: str) -> str:
        """Every container's log so far (a `down` deletes the containers, and their logs)."""
        text = self("logs", "--no-color", capture=True, check=False)
        (WORK / f"logs-{tag}.txt").write_text(text)
        return text

    def sql(self, query: str) -> list[list[str]]:
        (pg,) = self.containers("postgres")
        out = run(
            [
                "docker",
                "exec",
                pg,
                "psql",
                "-h",
                "/var/run/postgresql",
                "-p",
                str(self.pg_port),
                "-U",
                "coachlab",
                "-d",
                "coachlab",
                "-AtF",
                "\t",
                "-c",
                query,
            ],
            capture=True,
            env={**os.environ},
        ).stdout
        return [line.split("\t") for line in out.splitlines() if line]

    # -- the API -----------------------------------------------------------------------

    def create_study(self, body: dict[str, Any]) -> str:
        r = httpx.post(
            f"{self.url}/api/v1/studies",
            json=body,
            timeout=60,
            headers={"Authorization": f"Bearer {self.token}"},
        )
        r.raise_for_status()
        return str(r.json()["id"])

    def export(self, study: str) -> bytes:
        r = httpx.get(
            f"{self.url}/api/v1/studies/{study}/export",
            params={"format": "jsonl"},
            headers={"Authorization": f"Bearer {self.token}"},
            timeout=120,
        )
        r.raise_for_status()
        return r.content

    def simulate(
        self, study: str, tag: str, sessions: int = 1, seed: int = 0
    ) -> list[dict[str, Any]]:
        out = WORK / f"simulate-{tag}.json"
        cmd = [
            str(BIN / "coachlab"),
            "simulate",
            "--url",
            self.url,
            "--study",
            study,
            "--teacher",
            "perfect",
            "--sessions",
            str(sessions),
            "--concurrency",
            str(sessions),
            "--seed",
            str(seed),
            "--token",
            self.token,
            "--json",
            str(out),
        ]
        # From WORK: the checkout's own .env (if any) is not this stack's.
        p = subprocess.run(cmd, cwd=WORK, capture_output=True, text=True, timeout=1200)
        (WORK / f"simulate-{tag}.log").write_text(p.stdout + p.stderr)
        if p.returncode != 0:
            raise SystemExit(
                f"coachlab simulate ({tag}) failed ({p.returncode}):\n"
                f"{(p.stdout + p.stderr)[-3000:]}"
            )
        runs: list[dict[str, Any]] = json.loads(out.read_text())
        return runs


def rows_of(export: bytes) -> list[dict[str, Any]]:
    return [json.loads(line) for line in export.decode().splitlines() if line.strip()]


def check(cond: bool, what: str) -> None:
    if not cond:
        raise SystemExit(f"FAILED: {what}")
    log(f"ok: {what}")


def server_processes(stack: Stack) -> int:
    """API processes in the server container: uvicorn's spawned workers, or the one."""
    (sid,) = stack.containers("server")
    top = run(["docker", "top", sid, "-o", "pid,args"], capture=True).stdout.splitlines()[1:]
    spawned = [ln for ln in top if "multiprocessing.spawn" in ln and "spawn_main" in ln]
    return len(spawned) or 1


# -- the test -----------------------------------------------------------------------------


def main() -> int:
    WORK.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    try:
        engine = start_engine()
    except Skip as why:
        print(f"SKIPPED: make test-compose: {why}", flush=True)
        return 0
    figures: dict[str, Any] = {}
    stack: Stack | None = None
    try:
        compose = compose_cmd()
        version = run([*compose, "version"], capture=True).stdout.splitlines()[0]
        log(f"compose: {shlex.join(compose)} ({version})")

        # The files: valid with and without the gpu profile, alone and in host mode.
        probe = WORK / "config.env"
        probe.write_text("POSTGRES_PASSWORD=p\nCOACHLAB_RESEARCHER_TOKEN=t\n")
        for extra in ([], ["-f", "docker-compose.yml", "-f", "docker-compose.host.yml"]):
            for profile in ([], ["--profile", "gpu"]):
                services = run(
                    [*compose, "--env-file", str(probe), *extra, *profile, "config", "--services"],
                    capture=True,
                ).stdout.split()
                want = {"postgres", "server", "worker-render", "worker-coach", "worker-sysid"}
                if profile:
                    want.add("worker-render-gpu")
                # (docker-compose 1.29's config lists profiled services always; `up` does not
                # start them, checked below.)
                check(
                    want <= set(services),
                    f"compose config {' '.join(extra + profile) or '(default)'}: "
                    f"{', '.join(sorted(services))}",
                )

        base = ensure_base_image()
        log(f"base image {BASE_IMAGE}: {base}")
        times = build_images()
        figures["build_s"] = {k: round(v, 1) for k, v in times.items()}
        log("built: " + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()))

        uid = run(
            ["docker", "run", "--rm", "--network", "none", IMAGE, "id", "-u"], capture=True
        ).stdout.strip()
        check(uid != "0", f"the image runs as uid {uid} (non-root)")
        helped = run(
            ["docker", "run", "--rm", "--network", "none", IMAGE, "coachlab", "--help"],
            capture=True,
        )
        check("serve" in helped.stdout, "`docker run IMAGE coachlab --help` works")

        stack = Stack(compose)
        stack("down", "-v", "--remove-orphans", check=False)  # a previous run's leftovers
        figures["first_up_healthy_s"] = round(stack.up(), 1)
        log(
            f"stack healthy after {figures['first_up_healthy_s']} s "
            f"(API {stack.url}, PostgreSQL 127.0.0.1:{stack.pg_port})"
        )
        check(not stack.containers("worker-render-gpu"), "no gpu worker without --profile gpu")
        health = httpx.get(f"{stack.url}/api/v1/health", timeout=10).json()
        check(health.get("database") == "postgresql+psycopg", f"health: {health}")

        # A study of each kind, one simulated participant each.
        pref = stack.create_study(PREFERENCE_STUDY)
        fb = stack.create_study(FEEDBACK_STUDY)
        log(f"studies: preference {pref}, feedback {fb}")
        runs = {pref: stack.simulate(pref, "pref-1"), fb: stack.simulate(fb, "fb-1")}
        answers = {s: sum(r["answers"] for r in rs) for s, rs in runs.items()}
        before = {s: stack.export(s) for s in (pref, fb)}
        for s in (pref, fb):
            rows = rows_of(before[s])
            check(
                len(rows) == answers[s] > 0,
                f"study {s}: {len(rows)} rows exported = {answers[s]} answers given",
            )
            (WORK / f"export-{s}-before.jsonl").write_bytes(before[s])

        # down && up: the volumes keep everything.
        logs = [stack.save_logs("before-restart")]
        stack("down")
        figures["restart_healthy_s"] = round(stack.up(), 1)
        after = {s: stack.export(s) for s in (pref, fb)}
        for s in (pref, fb):
            (WORK / f"export-{s}-after.jsonl").write_bytes(after[s])
            check(
                after[s] == before[s],
                f"study {s}: export after down/up identical ({len(rows_of(before[s]))} rows "
                f"before, {len(rows_of(after[s]))} after)",
            )
        figures["rows_before_restart"] = {s: len(rows_of(before[s])) for s in before}
        figures["rows_after_restart"] = {s: len(rows_of(after[s])) for s in after}

        # Scaled: two render workers, two API processes, concurrent participants.
        stack.write_env(web_concurrency=2)
        figures["scaled_healthy_s"] = round(stack.up("--scale", "worker-render=2"), 1)
        renderers = stack.containers("worker-render")
        check(len(renderers) == 2, f"{len(renderers)} render worker containers")
        procs = server_processes(stack)
        check(procs == 2, f"{procs} API processes in the server container")
        more = stack.simulate(pref, "pref-2", sessions=3, seed=1)
        more_fb = stack.simulate(fb, "fb-2", sessions=2, seed=1)
        runs[pref] += more
        runs[fb] += more_fb
        answers = {s: sum(r["answers"] for r in rs) for s, rs in runs.items()}
        final = {s: rows_of(stack.export(s)) for s in (pref, fb)}
        for s in (pref, fb):
            ids = [(r["session_id"], r["answer_id"]) for r in final[s]]
            check(len(ids) == len(set(ids)), f"study {s}: no answer exported twice")
            check(
                len(final[s]) == answers[s],
                f"study {s}: {len(final[s])} rows = {answers[s]} answers given "
                f"({len(runs[s])} sessions): none lost, none doubled",
            )
            old = [json.loads(line) for line in before[s].decode().splitlines()]
            check(all(r in final[s] for r in old), f"study {s}: the first session's rows kept")
        figures["rows_final"] = {s: len(final[s]) for s in final}
        figures["answers_given"] = answers

        # The jobs: each done once, by one worker.
        per_worker = stack.sql(
            "SELECT kind, claimed_by, count(*) FROM jobs WHERE status = 'done' "
            "GROUP BY kind, claimed_by ORDER BY kind, claimed_by"
        )
        statuses = dict(
            (k, int(n)) for k, n in stack.sql("SELECT status, count(*) FROM jobs GROUP BY status")
        )
        # A done job claimed more often than its failed attempts explain was claimed twice.
        logs.append(stack.save_logs("final"))
        failed: dict[int, int] = {}
        reasons: dict[str, int] = {}
        for text in logs:
            lines = text.splitlines()
            for i, line in enumerate(lines):
                m = re.search(r"\b(render|coach|sysid) job (\d+) failed:", line)
                if m is None:
                    continue
                failed[int(m.group(2))] = failed.get(int(m.group(2)), 0) + 1
                errs = (
                    re.search(r"\| (\S+(Error|Detected|Exception)\b)", ln)
                    for ln in lines[i : i + 80]
                )
                err = next((e.group(1) for e in errs if e), "unknown")
                reasons[err] = reasons.get(err, 0) + 1
        claims = stack.sql("SELECT id, attempts FROM jobs WHERE status = 'done'")
        twice = sum(max(0, int(n) - 1 - failed.get(int(i), 0)) for i, n in claims)
        retried = sum(1 for i, n in claims if int(n) > 1)
        dup_keys = int(stack.sql("SELECT count(*) - count(DISTINCT dedupe_key) FROM jobs")[0][0])
        figures["failed_attempts_retried"] = {"jobs": retried, "reasons": reasons}
        figures["jobs_by_status"] = statuses
        figures["jobs_done_per_worker"] = [
            {"kind": k, "worker": w, "done": int(n)} for k, w, n in per_worker
        ]
        figures["jobs_claimed_more_than_once"] = twice
        figures["duplicate_dedupe_keys"] = dup_keys
        check(twice == 0, "no done job was claimed twice (claims = 1 + its failed attempts)")
        check(dup_keys == 0, "no dedupe key queued twice")
        render_workers = {w for k, w, _ in per_worker if k == "render"}
        log(f"render jobs done by {len(render_workers)} distinct workers")

        figures["wall_s"] = round(time.monotonic() - t_start, 1)
        print("\ncompose test figures:")
        print(f"  builds (s): {figures['build_s']}")
        print(
            f"  healthy after up: {figures['first_up_healthy_s']} s, after down/up: "
            f"{figures['restart_healthy_s']} s, scaled: {figures['scaled_healthy_s']} s"
        )
        for s in (pref, fb):
            print(
                f"  study {s}: rows exported before restart {figures['rows_before_restart'][s]}, "
                f"after {figures['rows_after_restart'][s]} (identical), after scaling "
                f"{figures['rows_final'][s]} = answers given {answers[s]}"
            )
        print(f"  jobs by status: {statuses}")
        print("  jobs done per worker:")
        for row in figures["jobs_done_per_worker"]:
            print(f"    {row['kind']:7s} {row['worker']}: {row['done']}")
        print(f"  done jobs retried after a failed attempt: {retried} {reasons or ''}")
        print(
            f"  duplicates: {twice + dup_keys} (done jobs claimed twice: {twice}, "
            f"dedupe keys twice: {dup_keys}); answers lost: 0, doubled: 0"
        )
        print(f"  wall time: {figures['wall_s']} s")
        (WORK / "figures.json").write_text(json.dumps(figures, indent=2) + "\n")
        return 0
    finally:
        if stack is not None and os.environ.get("COACHLAB_COMPOSE_KEEP") != "1":
            stack("logs", "--no-color", check=False)  # into compose.log, for a post-mortem
            stack("down", "-v", "--remove-orphans", check=False)
        stop_engine(engine)


if __name__ == "__main__":
    raise SystemExit(main())
