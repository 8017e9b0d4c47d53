# Host networking: every service in the host's network namespace, listening on 127.0.0.1
# only, for hosts whose Docker engine runs without a bridge network (`dockerd
# --bridge=none --iptables=false`, as the compose test does: deploy/test_compose.py).
#
#   docker compose -f docker-compose.yml -f docker-compose.host.yml up -d
#
# The API then listens on 127.0.0.1:${COACHLAB_PORT:-8000} and PostgreSQL on
# 127.0.0.1:${COACHLAB_PG_PORT:-5432} of the host itself (the ports of docker-compose.yml
# are not used in this mode); pick free ports where something else listens there.
x-host-env: &host-env
  COACHLAB_DATABASE_URL: postgresql+psycopg://coachlab:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}@127.0.0.1:${COACHLAB_PG_PORT:-5432}/coachlab
  COACHLAB_HOST: 127.0.0.1
  COACHLAB_PORT: ${COACHLAB_PORT:-8000}

services:
  postgres:
    network_mode: host
    command: ["postgres", "-c", "listen_addresses=127.0.0.1", "-c", "port=${COACHLAB_PG_PORT:-5432}"]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -h 127.0.0.1 -p ${COACHLAB_PG_PORT:-5432} -U coachlab -d coachlab"]
  server:
    network_mode: host
    environment: *host-env
  worker-render:
    network_mode: host
    environment: *host-env
  worker-coach:
    network_mode: host
    environment: *host-env
  worker-sysid:
    network_mode: host
    environment: *host-env
  worker-render-gpu:
    network_mode: host
    environment: *host-env
