# The compose test's own settings (deploy/test_compose.py), over docker-compose.yml and
# docker-compose.host.yml: PostgreSQL from Debian's package (deploy/postgres/; no image
# registry is needed), and tiny checkpoints (`pretrain --quick`, seconds) instead of the
# full pretraining on first start.
services:
  postgres:
    image: ${COACHLAB_POSTGRES_IMAGE:-coachlab-postgres:15}
  server:
    command: ["coachlab", "serve", "--no-workers", "--quick-pretrain"]
