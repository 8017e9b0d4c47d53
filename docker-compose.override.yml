# Added by Compose to docker-compose.yml whenever no file is named with -f (a plain
# `docker compose up`): the API published on the host, by default on 127.0.0.1:8000 only
# (COACHLAB_PUBLISH, e.g. 0.0.0.0:8000; put a TLS proxy in front of it). It is a file of
# its own because host networking (docker-compose.host.yml) must not publish ports.
# Naming files with -f? Name this one too: -f docker-compose.yml -f docker-compose.override.yml
services:
  server:
    ports:
      - "${COACHLAB_PUBLISH:-127.0.0.1:8000}:8000"
