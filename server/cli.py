"""`coachlab serve`, `coachlab worker render|coach|sysid`, `coachlab simulate`, `bench api`."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

from server.services.jobs import JOB_KINDS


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
    serve.set_defaults(func=_serve)

    worker = sub.add_parser("worker", help="run one worker against the configured database")
    worker.add_argument("kind", choices=JOB_KINDS)
    worker.set_defaults(func=_worker)

    sim = sub.add_parser("simulate", help="simulated participants through the HTTP API")
    sim.add_argument("--url", required=True, help="server base URL, e.g. http://127.0.0.1:8000")
    sim.add_argument("--study", required=True, help="study id")
    sim.add_argument("--teacher", default="perfect", help="perfect | mistake:EPS | bpref:...")
    sim.add_argument("--sessions", type=int, default=1)
    sim.add_argument("--concurrency", type=int, default=1)
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument(
        "--token", default=None, help="researcher token (default COACHLAB_RESEARCHER_TOKEN)"
    )
    sim.add_argument("--json", type=Path, default=None, help="also write the runs as JSON")
    sim.set_defaults(func=_simulate)

    _register_bench(sub)


def _register_bench(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add `bench api` to core's `bench` command (if core has not registered it already)."""
    bench = sub.choices.get("bench")
    if bench is None:
        return
    names = next((a for a in bench._actions if isinstance(a, argparse._SubParsersAction)), None)
    if names is None or "api" in names.choices:
        return
    from server import bench_api

    p = names.add_parser("api", help=(bench_api.__doc__ or "").splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="JSON file to write")
    bench_api.add_arguments(p)

    def run(args: argparse.Namespace) -> int:
        result = bench_api.run(args)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps({k: v for k, v in result.items() if not k.startswith("all_")}, indent=2))
        return 0

    p.set_defaults(func=run)


def _pretrain_if_needed(settings: object) -> None:
    from core.policy.learned import checkpoint_path
    from server.settings import Settings

    assert isinstance(settings, Settings)
    missing = [
        t
        for t in ("wipe", "push")
        if not checkpoint_path(t, "policy", settings.models_dir).is_file()
    ]
    if not missing:
        return
    from core.cli import build_parser

    parser = build_parser()
    choices = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if "pretrain" not in choices.choices:
        print(
            f"no pretrained checkpoints for {missing} and no `coachlab pretrain` yet: "
            "the arm runs the expert controller P (sessions record this)",
            flush=True,
        )
        return
    for task in missing:
        print(f"pretraining {task} (no checkpoint yet; progress follows) ...", flush=True)
        cmd = [sys.executable, "-m", "core.cli", "pretrain", "--task", task]
        if settings.models_dir is not None:
            cmd += ["--models-dir", str(settings.models_dir)]
        rc = subprocess.call(cmd)
        if rc != 0:
            print(f"pretraining {task} failed (exit {rc}): falling back to the expert", flush=True)


def _serve(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import uvicorn

    from server.app import create_app
    from server.bootstrap import bootstrap, migrate
    from server.db import make_engine, make_session_factory
    from server.settings import DEFAULT_RESEARCHER_TOKEN, Settings
    from server.workers.runner import start_threads

    settings = Settings()
    host = args.host or settings.host
    port = args.port or settings.port
    if not args.no_pretrain:
        _pretrain_if_needed(settings)
    migrate(settings)
    factory = make_session_factory(make_engine(settings))
    demos = bootstrap(settings, factory)
    app = create_app(settings, factory)
    workers = [] if args.no_workers else start_threads(settings)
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
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning")
    finally:
        for w in workers:
            w.stop.set()
    return 0


def _worker(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from server.settings import Settings
    from server.workers.runner import Worker

    w = Worker(args.kind, Settings())
    print(f"coachlab worker {args.kind} ({w.worker_id}) polling", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        w.run()
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from server.settings import Settings
    from server.simulate import format_curves, simulate

    token = args.token or os.environ.get("COACHLAB_RESEARCHER_TOKEN") or Settings().researcher_token
    runs = simulate(
        args.url, args.study, args.teacher, token, args.sessions, args.concurrency, args.seed
    )
    print(format_curves(runs))
    if args.json is not None:
        args.json.write_text(json.dumps([r.__dict__ for r in runs], indent=2) + "\n")
    return 1 if any(r.error for r in runs) else 0
