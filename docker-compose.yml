# CoachLab at scale: one API server, one worker of each kind, PostgreSQL 15.
# Clips live on a shared volume (content-addressed); everything else in PostgreSQL.
# The image is built from the repository (a Dockerfile installing `pip install -e .`
# with Mesa EGL); set COACHLAB_RESEARCHER_TOKEN (32+ characters, 10+ different: e.g.
# `python -c 'import secrets; print(secrets.token_urlsafe(32))'`) and POSTGRES_PASSWORD in .env.
x-coachlab-env: &coachlab-env
  COACHLAB_ENVIRONMENT: production
  COACHLAB_DATABASE_URL: postgresql+psycopg://coachlab:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@postgres:5432/coachlab
  COACHLAB_RESEARCHER_TOKEN: ${COACHLAB_RESEARCHER_TOKEN:?set COACHLAB_RESEARCHER_TOKEN}
  COACHLAB_DATA_DIR: /data
  COACHLAB_CLIPS_DIR: /data/clips
  COACHLAB_MODELS_DIR: /models
  MUJOCO_GL: egl
  PYOPENGL_PLATFORM: egl

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: coachlab
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
      POSTGRES_DB: coachlab
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U coachlab -d coachlab"]
      interval: 5s
      retries: 10

  server:
    build: .
    image: coachlab:latest
    command: ["coachlab", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-workers"]
    environment: *coachlab-env
    ports:
      - "8000:8000"
    volumes:
      - clips:/data/clips
      - models:/models
    depends_on:
      postgres:
        condition: service_healthy

  worker-render:
    image: coachlab:latest
    command: ["coachlab", "worker", "render"]
    environment: *coachlab-env
    volumes:
      - clips:/data/clips
      - models:/models
    depends_on:
      - server

  worker-coach:
    image: coachlab:latest
    command: ["coachlab", "worker", "coach"]
    environment: *coachlab-env
    volumes:
      - models:/models
    depends_on:
      - server

  worker-sysid:
    image: coachlab:latest
    command: ["coachlab", "worker", "sysid"]
    environment: *coachlab-env
    volumes:
      - models:/models
    depends_on:
      - server

volumes:
  pgdata:
  clips:
  models:
