# CoachLab at scale: PostgreSQL 15, the API server and one worker of each kind, all from
# one image (Dockerfile). Clips live on a shared volume (content-addressed), checkpoints on
# another (the server pretrains into it on first start), everything else in PostgreSQL.
#
#   cp .env.example .env      # then set POSTGRES_PASSWORD and COACHLAB_RESEARCHER_TOKEN
#   docker compose up -d --build                       # or docker-compose (1.29) alike
#   docker compose up -d --scale worker-render=3       # more render workers, one queue
#   docker compose --profile gpu up -d                 # plus a render worker on an NVIDIA GPU
#
# The API is published on 127.0.0.1:8000 (COACHLAB_PUBLISH, docker-compose.override.yml,
# which Compose adds unless files are named with -f): put a TLS proxy in front.
# docs/deploy.md: secrets, scaling, the gpu profile, air-gapped builds, host networking.
x-coachlab-env: &coachlab-env
  COACHLAB_ENVIRONMENT: production
  COACHLAB_DATABASE_URL: postgresql+psycopg://coachlab:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}@postgres:5432/coachlab
  COACHLAB_RESEARCHER_TOKEN: ${COACHLAB_RESEARCHER_TOKEN:?set COACHLAB_RESEARCHER_TOKEN in .env}
  COACHLAB_DATA_DIR: /data
  COACHLAB_CLIPS_DIR: /data/clips
  COACHLAB_MODELS_DIR: /models
  MUJOCO_GL: egl
  PYOPENGL_PLATFORM: egl

# A worker is healthy while the database takes a write (the API's own probe); a worker
# that dies ends its container, which `restart` brings back.
x-worker: &worker
  image: ${COACHLAB_IMAGE:-coachlab:latest}
  init: true  # signals reach the worker (as PID 1 it would ignore SIGTERM)
  restart: unless-stopped
  environment: *coachlab-env
  depends_on:
    server:
      condition: service_healthy
  healthcheck:
    test: ["CMD", "python3", "-c", "import sys; from server.settings import Settings; from server.db import make_engine, make_session_factory, write_probe; sys.exit(write_probe(make_session_factory(make_engine(Settings()))) is not None)"]
    interval: 30s
    timeout: 10s
    retries: 3
    start_period: 30s

services:
  postgres:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: coachlab
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
      POSTGRES_DB: coachlab
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U coachlab -d coachlab"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 30s

  server:
    build:
      context: .
      args:
        BASE_IMAGE: ${COACHLAB_BASE_IMAGE:-debian:bookworm-slim}
        PIP_SOURCE: ${COACHLAB_PIP_SOURCE:-auto}
    image: ${COACHLAB_IMAGE:-coachlab:latest}
    # Migrates (one process at a time: an advisory lock) and serves; if the models volume
    # holds no checkpoints it pretrains into it beside serving (progress in `docker compose
    # logs server`); restart the workers once it says the models are ready.
    command: ["coachlab", "serve", "--no-workers"]
    init: true
    restart: unless-stopped
    environment:
      <<: *coachlab-env
      COACHLAB_WEB_CONCURRENCY: ${COACHLAB_WEB_CONCURRENCY:-1}
    # Published by docker-compose.override.yml (which a plain `up` adds): the host network
    # mode (docker-compose.host.yml) must not publish ports.
    volumes:
      - clips:/data/clips
      - models:/models
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:  # GET /api/v1/health: 200 only while the database takes a write
      test: ["CMD", "python3", "-c", "import os, urllib.request as u; u.urlopen('http://127.0.0.1:%s/api/v1/health' % os.environ.get('COACHLAB_PORT', '8000'), timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 30m  # the first start's pretraining (minutes); healthy once it serves

  worker-render:
    <<: *worker
    command: ["coachlab", "worker", "render"]
    volumes:
      - clips:/data/clips
      - models:/models

  worker-coach:
    <<: *worker
    command: ["coachlab", "worker", "coach"]
    volumes:
      - models:/models

  worker-sysid:
    <<: *worker
    command: ["coachlab", "worker", "sysid"]
    volumes:
      - models:/models

  # `--profile gpu`: a render worker on an NVIDIA GPU (NVIDIA Container Toolkit on the
  # host). The `graphics` capability mounts the driver's EGL library, which libglvnd
  # then prefers to Mesa's. It shares the queue with worker-render.
  worker-render-gpu:
    <<: *worker
    profiles: ["gpu"]
    command: ["coachlab", "worker", "render"]
    environment:
      <<: *coachlab-env
      MUJOCO_GL: egl
      NVIDIA_DRIVER_CAPABILITIES: compute,utility,graphics
    volumes:
      - clips:/data/clips
      - models:/models
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

volumes:
  pgdata:
  clips:
  models:
