"""Workers: one base loop (claim, run, heartbeat, stop) and a role per job kind.

Run in-process (threads) by `coachlab serve`, or standalone (`coachlab worker KIND`).
A role says how its jobs are held and done: an update role (COACH, system ID) claims,
applies and finishes a job in one transaction; the render role claims a job under a
lease that a heartbeat renews while it renders outside any transaction.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import traceback
from abc import ABC, abstractmethod
from typing import Any, ClassVar

from sqlalchemy.orm import Session, sessionmaker

from server.db import make_engine, make_session_factory, transaction
from server.models import Job, StudySession
from server.payloads import FeedbackRenderJob, InitJob, render_job, update_job
from server.services import jobs
from server.settings import Settings
from server.statuses import ClipFormat, JobKind

log = logging.getLogger("coachlab.worker")
FULL_CLAIM_EVERY_S = 1.0
"""An idle worker that only peeks (SQLite) still tries a real claim this often, so a
job whose lease ran out (its worker died) is picked up too."""


class Worker:
    """Claims jobs of one kind and has its role do them until `stop` is set."""

    def __init__(
        self, kind: str, settings: Settings, factory: sessionmaker[Session] | None = None
    ) -> None:
        if kind not in ROLES:
            raise ValueError(f"worker kind must be one of {jobs.JOB_KINDS}, got {kind!r}")
        self.kind = JobKind(kind)
        self.settings = settings
        self.factory = factory or make_session_factory(make_engine(settings))
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{kind}:{threading.get_ident()}"
        self.stop = threading.Event()
        self.ready = threading.Event()
        """Set once setup and warm-up are done, before the first claim."""
        self.processed = 0
        self.peek = jobs.QueuePeek(settings.database_url, kind)
        """Plain reads of the queue on SQLite (no write lock): is there work, what is next."""
        self.role = ROLES[self.kind](self)

    def _setup(self) -> None:
        import torch

        torch.set_num_threads(1)
        self.role.setup()

    def run_once(self) -> bool:
        """Claim and do one job; False when there was none."""
        if not self.role.run_once():
            return False
        self.processed += 1
        return True

    def fail(self, job_id: int, error: str) -> None:
        log.error("%s job %s failed:\n%s", self.kind, job_id, error)
        with transaction(self.factory) as db:
            jobs.fail(db, job_id, error, self.worker_id)

    def run(self) -> None:
        self._setup()
        self.role.warm_up()
        peek = self.peek
        last_claim = 0.0
        self.ready.set()
        while not self.stop.is_set():
            now = time.monotonic()
            if peek.usable and now - last_claim < FULL_CLAIM_EVERY_S and not peek.queued():
                self.stop.wait(self.settings.worker_poll_s)
                continue
            last_claim = now
            try:
                busy = self.run_once()
            except Exception:
                log.exception("%s worker loop error", self.kind)
                busy = False
            if not busy:
                self.stop.wait(self.settings.worker_poll_s)


class Role(ABC):
    """What a worker of one kind does with the jobs it claims."""

    kind: ClassVar[JobKind]

    def __init__(self, worker: Worker) -> None:
        self.worker = worker
        self.settings = worker.settings

    def setup(self) -> None:  # noqa: B027 (a role may need nothing loaded)
        """Load what the jobs need (controllers, simulators); before the first job."""

    def warm_up(self) -> None:  # noqa: B027 (most roles have no cold start)
        """Pay a cold start before the first job (when running a loop)."""

    @abstractmethod
    def run_once(self) -> bool:
        """Claim and do one job; False when there was none."""


class Controllers:
    """The low-level controller per task (the pretrained policy, else the expert), loaded
    on first use, with the label a session records for it."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._loaded: dict[str, tuple[Any, str]] = {}

    def _load(self, task: str) -> tuple[Any, str]:
        if task not in self._loaded:
            from core.policy.learned import load_or_expert
            from server.services.rendering import note_loaded_policy

            self._loaded[task] = load_or_expert(task, self.settings.models_dir)
            note_loaded_policy(task, self.settings.models_dir, self._loaded[task][1])
        return self._loaded[task]

    def controller(self, task: str) -> Any:
        return self._load(task)[0]

    def label(self, task: str) -> str:
        return self._load(task)[1]


class UpdateRole(Role):
    """Claim, apply and finish in ONE transaction: the new model version, the answer's
    applied_at, the next query and the job's 'done' commit together or not at all. A
    worker killed mid-update leaves the job queued (its claim rolls back with it)."""

    @abstractmethod
    def apply(self, db: Session, job: Job) -> None:
        """The job's update, inside the claiming transaction."""

    def run_once(self) -> bool:
        w = self.worker
        job_id = None
        try:
            with transaction(w.factory) as db:
                job = jobs.claim(db, self.kind, w.worker_id, self.settings.job_lease_s)
                if job is None:
                    return False
                job_id = job.id
                # Serialise one session's updates (coach and sysid both write its state):
                # a row lock on PostgreSQL; SQLite's BEGIN IMMEDIATE already serialises.
                db.get(StudySession, job.session_id, with_for_update=True)
                self.apply(db, job)
                jobs.finish(job)
        except Exception:
            if job_id is None:
                raise
            w.fail(job_id, traceback.format_exc())
        return True


class CoachRole(UpdateRole):
    """COACH: Eq 1 per feedback answer, then the next step planned with the new θ."""

    kind = JobKind.COACH

    def setup(self) -> None:
        # COACH is numpy (no checkpoint): loading its modules is all a first job could wait on.
        from server.services import coach_updates  # noqa: F401

    def apply(self, db: Session, job: Job) -> None:
        from server.services import coach_updates

        coach_updates.coach_job(db, job, self.settings)


class SysidRole(UpdateRole):
    """System ID: Eq 2/3 per preference answer, then the next query proposed; a session's
    first version reads a probe rollout in the true env."""

    kind = JobKind.SYSID

    def setup(self) -> None:
        self._controllers = Controllers(self.settings)
        self._probe_envs: dict[str, Any] = {}
        self._probes: dict[tuple[Any, ...], Any] = {}
        """Probe rollouts run ahead of their job (`_prepare_probe`), by arguments."""

    def warm_up(self) -> None:
        """Load before the first job what the first answers need: each task's controller
        and probe env (a session's first version), and the SI checkpoint and torch's
        update path (its first preference), so neither waits on a cold start."""
        from core.tasks import TASKS, make_env
        from server.services import sysid_updates
        from server.services.rendering import pipeline_version, policy_version

        for task in TASKS:
            self._controllers.controller(task)
            if task not in self._probe_envs:
                self._probe_envs[task] = make_env(task)
            policy_version(task, self.settings.models_dir)  # the clip cache's keys, hashed once
        pipeline_version()
        sysid_updates.warm_up(self.settings)

    def apply(self, db: Session, job: Job) -> None:
        from server.services import sysid_updates

        sysid_updates.sysid_job(db, job, self.settings, self._probe_rollout)

    def run_once(self) -> bool:
        self._prepare_probe()
        return super().run_once()

    def _prepare_probe(self) -> None:
        """A session's first version reads a probe rollout (a whole episode: the slowest
        part of any sysid job). When that job is next, run the rollout here, before the
        claim, so the update's transaction (on SQLite, the write lock every other
        writer waits for) does not hold it meanwhile; the update then finds it made."""
        from server.schemas import StudyConfig
        from server.services.studies import candidate_values, study_config

        w = self.worker
        if w.peek.usable:  # SQLite: a plain read, no write lock taken to look
            hint = w.peek.next_init()
            if hint is None:
                return
            true_phi, seed, config = hint
            cfg = StudyConfig.model_validate_json(config)
        else:
            with transaction(w.factory) as db:
                job = jobs.peek(db, self.kind, self.settings.job_lease_s)
                if job is None or not isinstance(update_job(job.payload), InitJob):
                    return
                s = db.get(StudySession, job.session_id)
                assert s is not None
                true_phi, seed, cfg = s.true_phi, s.seed, study_config(s.study)
        if true_phi is None:
            return
        from core.sysid.slices import PROBE_ROLLOUTS, probe_seeds

        values = candidate_values(cfg)
        # The arguments `sysid_updates._first_version` asks with (the middle of Φ).
        wanted = [
            (cfg.task, true_phi, float(values[len(values) // 2]), probe_seed, None)
            for probe_seed in probe_seeds(seed)
        ]
        if len(self._probes) + PROBE_ROLLOUTS > 8 and wanted[0] not in self._probes:
            self._probes.clear()  # stale sessions' episodes; keep one session's together
        for args in wanted:
            if args not in self._probes:
                self._probes[args] = self._rollout(*args)

    def _probe_rollout(
        self, task: str, phi: float, belief: float, seed: int, ticks: int | None
    ) -> Any:
        made = self._probes.pop((task, phi, belief, seed, ticks), None)
        return made if made is not None else self._rollout(task, phi, belief, seed, ticks)

    def _rollout(self, task: str, phi: float, belief: float, seed: int, ticks: int | None) -> Any:
        from core.sysid.slices import rollout_slices
        from core.tasks import make_env

        env = self._probe_envs.get(task)
        if env is None:
            env = self._probe_envs[task] = make_env(task)
        controller = self._controllers.controller(task)
        return rollout_slices(env, controller, phi, belief, seed, ticks)


class RenderRole(Role):
    """Feedback branches and preference clips. Rendering commits clip by clip outside the
    claim, so the claim is a lease that a heartbeat renews; a killed worker's job is
    re-claimed once the lease runs out (rendering is idempotent: each step re-checks what
    is already stored)."""

    kind = JobKind.RENDER

    def setup(self) -> None:
        from core.clips import FeedbackSimulator, PreferenceSimulator, worker_renderer
        from core.render.state_clip import StateRecorder

        s = self.settings
        self._controllers = Controllers(s)
        self._sessions: dict[str, tuple[str, ClipFormat]] = {}
        self._renderer = worker_renderer(s.clip_root, s.render_width, s.render_height)
        recorder = StateRecorder()
        wipe = self._controllers.controller("wipe")
        # Per clip format: MP4s rendered with EGL, or state clips (simulation only).
        self._feedback = {
            ClipFormat.MP4: FeedbackSimulator(self._renderer, wipe),
            ClipFormat.STATE: FeedbackSimulator(recorder, wipe),
        }
        self._preference = {
            ClipFormat.MP4: PreferenceSimulator(self._renderer, self._controllers.controller),
            ClipFormat.STATE: PreferenceSimulator(recorder, self._controllers.controller),
        }

    def warm_up(self) -> None:
        for sim in self._preference.values():
            sim.warm_up()  # the envs and controllers; for video the GL context and encoder

    def run_once(self) -> bool:
        w = self.worker
        with transaction(w.factory) as db:
            job = jobs.claim_render(db, w.worker_id, self.settings.job_lease_s)
            if job is None:
                return False
            db.expunge(job)
        beat = _Heartbeat(w.factory, job.id, w.worker_id, self.settings.job_lease_s)
        beat.start()
        try:
            self._render(job)
            beat.stop()
            with transaction(w.factory) as db:
                jobs.finish_held(db, job.id, w.worker_id)
        except Exception:
            beat.stop()
            w.fail(job.id, traceback.format_exc())
        return True

    def _render(self, job: Job) -> None:
        from server.services.rendering import render_feedback, render_preference

        labels = self._controllers
        task, fmt = self._session_of(job)
        if isinstance(render_job(job.payload), FeedbackRenderJob):
            render_feedback(self.worker.factory, job, self._feedback[fmt], labels.label("wipe"))
        else:
            render_preference(
                self.worker.factory, job, self._preference[fmt], labels.label(task), self.settings
            )

    def _session_of(self, job: Job) -> tuple[str, ClipFormat]:
        """A session's task and clip format never change: asked once per session."""
        from server.services.rendering import live_format
        from server.services.studies import study_config

        hit = self._sessions.get(job.session_id)
        if hit is None:
            with transaction(self.worker.factory) as db:
                s = db.get(StudySession, job.session_id)
                assert s is not None, f"job {job.id} names no session"
                hit = (s.study.task, live_format(study_config(s.study)))
            if len(self._sessions) > 4096:
                self._sessions.clear()
            self._sessions[job.session_id] = hit
        return hit


ROLES: dict[str, type[Role]] = {r.kind: r for r in (RenderRole, CoachRole, SysidRole)}
"""The role of each job kind (every JobKind has one)."""


class _Heartbeat:
    """Renews a claimed job's lease (claimed_at) every lease/3 s while this worker holds it."""

    def __init__(
        self, factory: sessionmaker[Session], job_id: int, worker_id: str, lease_s: float
    ) -> None:
        self.factory = factory
        self.job_id = job_id
        self.worker_id = worker_id
        self.every = max(lease_s / 3.0, 0.05)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="coachlab-lease", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            try:
                with transaction(self.factory) as db:
                    jobs.renew_lease(db, self.job_id, self.worker_id)
            except Exception:  # a missed beat only shortens the lease
                log.exception("lease heartbeat for job %s failed", self.job_id)


def start_threads(settings: Settings, kinds: tuple[str, ...] = jobs.JOB_KINDS) -> list[Worker]:
    """Start one daemon thread per worker kind; set each `.stop` to end them."""
    workers = [Worker(k, settings) for k in kinds]
    for w in workers:
        threading.Thread(target=w.run, name=f"coachlab-{w.kind}", daemon=True).start()
    return workers
