"""`coachlab serve`, `worker render|coach|sysid`, `simulate`, `researcher add|list` and
`jobs retry`."""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from server.services.jobs import JOB_KINDS
from server.statuses import JobKind

CLI = (sys.executable, "-m", "coachlab.cli")
"""How `coachlab serve` starts its pretraining and render worker subprocesses."""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    serve = sub.add_parser("serve", help="start the web app (migrations, demo studies, workers)")
    serve.add_argument("--host", default=None, help="bind address (default COACHLAB_HOST)")
    serve.add_argument("--port", type=int, default=None, help="port (default COACHLAB_PORT)")
    serve.add_argument(
        "--no-workers",
        action="store_true",
        help="run only the API; start `coachlab worker ...` separately",
    )
    serve.add_argument(
        "--no-pretrain", action="store_true", help="skip pretraining even if no checkpoints exist"
    )
    serve.add_argument(
        "--quick-pretrain",
        action="store_true",
        help="if checkpoints are missing, make tiny ones (`pretrain --quick`, ~10 s a task) "
        "instead of the full models (in the background: wipe ~1.5 min, push ~6 min)",
    )
    serve.add_argument(
        "--render-workers",
        type=int,
        default=2,
        metavar="N",
        help="render workers as separate processes (`coachlab worker render`), so rendering "
        "does not share the API's GIL (default 2; 0: one render thread in this process)",
    )
    serve.add_argument(
        "--web-concurrency",
        type=int,
        default=None,
        metavar="N",
        help="API server processes (uvicorn workers) sharing the port, meant for PostgreSQL "
        "(default COACHLAB_WEB_CONCURRENCY, else 1)",
    )
    serve.set_defaults(func=_serve)

    worker = sub.add_parser("worker", help="run one worker against the configured database")
    worker.add_argument("kind", choices=JOB_KINDS)
    worker.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)
    worker.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)
    worker.set_defaults(func=_worker)

    sim = sub.add_parser("simulate", help="simulated participants through the HTTP API")
    sim.add_argument("--url", required=True, help="server base URL, e.g. http://127.0.0.1:8000")
    sim.add_argument("--study", required=True, help="study id")
    sim.add_argument(
        "--teacher",
        default="perfect",
        help="perfect | wrong:W | visible | visible:EPS | bpref:... | pixel[:EPS|:bpref:...] "
        "(pixel: judges the clip bytes and the query JSON only)",
    )
    sim.add_argument("--sessions", type=int, default=1)
    sim.add_argument("--concurrency", type=int, default=1)
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument(
        "--token", default=None, help="researcher token (default COACHLAB_RESEARCHER_TOKEN)"
    )
    sim.add_argument("--json", type=Path, default=None, help="also write the runs as JSON")
    sim.add_argument(
        "--crowd",
        default=None,
        metavar="MIX",
        help="a mix of teachers, one session each, e.g. 'perfect:4,wrong:0.3:4,random:4' "
        "(instead of --teacher/--sessions); then prints the study's reliability ranking",
    )
    sim.add_argument(
        "--out", type=Path, default=None, help="with --crowd: write the ranking as JSON"
    )
    sim.set_defaults(func=_simulate)

    researcher = sub.add_parser("researcher", help="researcher accounts (own tokens and studies)")
    rsub = researcher.add_subparsers(dest="researcher_cmd", required=True)
    radd = rsub.add_parser("add", help="add a researcher and print its token (shown once)")
    radd.add_argument("name")
    radd.add_argument("--json", action="store_true", help="print {id, name, token} as JSON")
    radd.set_defaults(func=_researcher_add)
    rlist = rsub.add_parser("list", help="list researchers (ids and names; tokens are hashed)")
    rlist.set_defaults(func=_researcher_list)

    jobs_cmd = sub.add_parser("jobs", help="the job queue: re-run failed jobs")
    jsub = jobs_cmd.add_subparsers(dest="jobs_cmd", required=True)
    jretry = jsub.add_parser(
        "retry",
        help="queue failed jobs again now, with a fresh set of retries (once a fault's "
        "cause is fixed); prints each job it re-queued",
    )
    which = jretry.add_mutually_exclusive_group(required=True)
    which.add_argument("--study", metavar="ID", help="the failed jobs of this study's sessions")
    which.add_argument("--session", metavar="ID", help="the failed jobs of this session")
    which.add_argument("--all-failed", action="store_true", help="every failed job")
    jretry.set_defaults(func=_jobs_retry)


PRETRAIN_ESTIMATE = {"wipe": "~1.5 min", "push": "~6 min"}
"""A full `coachlab pretrain` per task on 2 cores (measured: wipe 90 s, push 352 s)."""


class BackgroundPretraining:
    """`coachlab pretrain` for each task without checkpoints, one after the other, in a
    subprocess beside the running server: the first page answers at once, with the
    expert P filming; the trained models are used from the next start (running workers
    keep the controller they loaded, and clips are keyed by it: `note_loaded_policy`)."""

    def __init__(self, tasks: list[str], models_dir: Path | None, quick: bool) -> None:
        self.tasks, self.models_dir, self.quick = tasks, models_dir, quick
        self.proc: subprocess.Popen[bytes] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="coachlab-pretrain", daemon=True)

    def start(self) -> BackgroundPretraining:
        self._thread.start()
        return self

    def _run(self) -> None:
        for task in self.tasks:
            if self._stop.is_set():
                return
            cmd = [*CLI, "pretrain", "--task", task, *(["--quick"] if self.quick else [])]
            if self.models_dir is not None:
                cmd += ["--models-dir", str(self.models_dir)]
            self.proc = subprocess.Popen(cmd)
            rc = self.proc.wait()
            if self._stop.is_set():
                return
            if rc != 0:
                print(
                    f"pretraining {task} failed (exit {rc}): the expert keeps filming", flush=True
                )
                continue
            print(f"pretraining {task}: done", flush=True)
        print(
            "pretrained models are ready: restart `coachlab serve` to film with them "
            "(until then the expert P films every clip)",
            flush=True,
        )

    def stop(self) -> None:
        self._stop.set()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def _pretrain_in_background(settings: object, quick: bool = False) -> BackgroundPretraining | None:
    """Start pretraining the tasks that have no checkpoint yet (None: none missing)."""
    from core.policy.learned import checkpoint_path
    from server.settings import Settings

    assert isinstance(settings, Settings)
    missing = [
        t
        for t in ("wipe", "push")
        if not checkpoint_path(t, "policy", settings.models_dir).is_file()
    ]
    if not missing:
        return None
    for task in missing:
        kind = "quick (~10 s)" if quick else f"full ({PRETRAIN_ESTIMATE[task]} on 2 cores)"
        print(
            f"pretraining {task} in the background: no checkpoint yet, {kind} "
            f"`coachlab pretrain --task {task}`; the expert P films until the next start",
            flush=True,
        )
    return BackgroundPretraining(missing, settings.models_dir, quick).start()


def _skip_final_collection() -> None:
    """Before a process that is done exits: move every object out of the garbage
    collector's reach (`gc.freeze`), so the interpreter's last full collection has
    nothing to walk. With the simulator, torch and the app loaded that collection took
    3-4 s, during which a stopped server or worker still ran; the memory goes back with
    the process anyway."""
    gc.freeze()


def _terminate(_signum: int, _frame: object) -> None:
    """SIGTERM handler of `coachlab serve`: take the Ctrl-C path (KeyboardInterrupt), so
    the cleanup that stops the workers runs. (uvicorn re-raises the signals it caught
    once it has shut down; with SIGTERM's default action that killed the process before
    its cleanup, and the render workers outlived it by seconds.)"""
    raise KeyboardInterrupt


def _serve(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import uvicorn

    from server.app import create_app
    from server.bootstrap import bootstrap, migrate
    from server.db import make_engine, make_session_factory
    from server.settings import DEFAULT_RESEARCHER_TOKEN, Settings
    from server.workers.runner import Worker, start_threads

    settings = Settings()
    host = args.host or settings.host
    port = args.port or settings.port
    migrate(settings)
    factory = make_session_factory(make_engine(settings))
    demos = bootstrap(settings, factory)
    app = create_app(settings, factory)
    procs: list[subprocess.Popen[bytes]] = []
    workers: list[Worker] = []
    pretraining = None
    try:  # from the first worker on: whatever ends this, the `finally` stops them all
        if args.no_workers:
            pass
        elif args.render_workers > 0:
            workers = start_threads(settings, (JobKind.COACH, JobKind.SYSID))
            cmd = [*CLI, "worker", JobKind.RENDER, "--exit-with-parent"]
            cmd += ["--parent-pid", str(os.getpid())]
            for _ in range(args.render_workers):
                procs.append(subprocess.Popen(cmd))
        else:
            workers = start_threads(settings)
        if not args.no_pretrain:
            pretraining = _pretrain_in_background(settings, quick=args.quick_pretrain)
        url = f"http://{host}:{port}"
        print(f"CoachLab at {url}  (API docs {url}/docs)", flush=True)
        for s in demos:
            print(f"  demo study {s.id}: {s.name}", flush=True)
        if settings.environment == "development":
            note = (
                " (the development default)"
                if settings.researcher_token == DEFAULT_RESEARCHER_TOKEN
                else ""
            )
            print(f"  researcher token: {settings.researcher_token}{note}", flush=True)
        if workers:
            print(f"  workers in-process: {', '.join(w.kind for w in workers)}", flush=True)
        if procs:
            pids = ", ".join(str(p.pid) for p in procs)
            print(f"  render worker processes: {pids}", flush=True)
        processes = args.web_concurrency or int(os.environ.get("COACHLAB_WEB_CONCURRENCY") or 1)
        if processes > 1:  # each process builds its app from the environment
            print(f"  API processes: {processes}", flush=True)
            uvicorn.run(
                "server.app:create_app",
                factory=True,
                host=host,
                port=port,
                workers=processes,
                # uvicorn kills a process that answers its supervisor's ping later than
                # this, starting ones included: 5 s (its default) is less than importing
                # the app takes on a busy machine, which then restarts them in a loop.
                timeout_worker_healthcheck=60,
                log_level="warning",
            )
        else:
            uvicorn.run(app, host=host, port=port, log_level="warning")
    except KeyboardInterrupt:
        pass  # Ctrl-C, or SIGTERM (`_terminate`): a requested shutdown, cleaned up below
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second TERM must not cut it short
        if pretraining is not None:
            pretraining.stop()
        for w in workers:
            w.stop.set()
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    _skip_final_collection()
    return 0


def _worker(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from server.settings import Settings
    from server.workers.runner import Worker

    w = Worker(args.kind, Settings())
    if args.exit_with_parent:  # started by `coachlab serve`: end when it does
        # The pid comes from the parent itself: read here, after a slow start (imports),
        # getppid() would already name init if the parent died meanwhile.
        parent = args.parent_pid if args.parent_pid is not None else os.getppid()

        def watch() -> None:
            while os.getppid() == parent:
                if w.stop.wait(1.0):
                    return
            w.stop.set()

        def on_term(_signum: int, _frame: object) -> None:
            w.stop.set()  # in the loop: stop after the current job
            if not w.ready.is_set():
                raise KeyboardInterrupt  # still loading: nothing claimed, nothing to finish

        threading.Thread(target=watch, daemon=True).start()
        signal.signal(signal.SIGTERM, on_term)
    print(f"coachlab worker {args.kind} ({w.worker_id}) polling", flush=True)

    def announce_ready() -> None:  # once loaded and warmed up, from the first claim on
        if w.ready.wait(timeout=3600):
            print(f"coachlab worker {args.kind} ({w.worker_id}) ready", flush=True)

    threading.Thread(target=announce_ready, daemon=True).start()
    with contextlib.suppress(KeyboardInterrupt):
        w.run()
    _skip_final_collection()
    return 0


def _researcher_add(args: argparse.Namespace) -> int:
    from server.bootstrap import migrate
    from server.db import make_engine, make_session_factory, transaction
    from server.services.researchers import add_researcher
    from server.settings import Settings

    settings = Settings()
    migrate(settings)
    with transaction(make_session_factory(make_engine(settings))) as db:
        r, token = add_researcher(db, args.name)
        rid, name = r.id, r.name
    if args.json:
        print(json.dumps({"id": rid, "name": name, "token": token}))
    else:
        print(f"researcher {name} ({rid})\ntoken (shown once, stored hashed): {token}")
    return 0


def _researcher_list(args: argparse.Namespace) -> int:
    from server.bootstrap import migrate
    from server.db import make_engine, make_session_factory, transaction
    from server.services.researchers import list_researchers
    from server.settings import Settings

    settings = Settings()
    migrate(settings)
    with transaction(make_session_factory(make_engine(settings))) as db:
        for r in list_researchers(db):
            print(f"{r.id}  {r.name}  {r.created_at:%Y-%m-%d %H:%M}")
    return 0


def _jobs_retry(args: argparse.Namespace) -> int:
    from server.bootstrap import migrate
    from server.db import make_engine, make_session_factory, transaction
    from server.services import jobs
    from server.settings import Settings

    settings = Settings()
    migrate(settings)
    with transaction(make_session_factory(make_engine(settings))) as db:
        done = jobs.requeue_failed(db, study_id=args.study, session_id=args.session)
        lines = [
            f"re-queued job {j.id} ({j.kind} {j.dedupe_key}, session {j.session_id}): "
            f"last error {jobs.short_error(j.error, paths=True)}"
            for j in done
        ]
    print("\n".join([*lines, f"{len(lines)} failed job(s) re-queued"]))
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from server.settings import Settings
    from server.simulate import format_curves, simulate

    token = args.token or os.environ.get("COACHLAB_RESEARCHER_TOKEN") or Settings().researcher_token
    if args.crowd is not None:
        return _simulate_crowd(args, token)
    runs = simulate(
        args.url, args.study, args.teacher, token, args.sessions, args.concurrency, args.seed
    )
    print(format_curves(runs))
    if args.json is not None:
        args.json.write_text(json.dumps([r.__dict__ for r in runs], indent=2) + "\n")
    return 1 if any(r.error for r in runs) else 0


def _simulate_crowd(args: argparse.Namespace, token: str) -> int:
    from server.simulate import format_crowd, parse_crowd, simulate_crowd

    try:
        crowd = parse_crowd(args.crowd)
    except ValueError as err:
        print(f"coachlab simulate: {err}", file=sys.stderr)
        return 2
    report = simulate_crowd(args.url, args.study, crowd, token, args.concurrency, args.seed)
    print(format_crowd(report))
    if args.out is not None:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 1 if any(m["error"] for m in report["members"]) else 0
