# CoachLab's image: the project's wheel (with three.js) and CPU torch in a virtualenv on
# Debian bookworm's Python 3.11, Mesa EGL for headless MuJoCo rendering, a non-root user.
# One image for the API server and the three workers (docker-compose.yml); docs/deploy.md.
#
#   docker build -t coachlab:latest .                       # pip from the package index
#   deploy/wheelhouse.sh && docker build --build-arg PIP_SOURCE=wheelhouse -t coachlab:latest .
#
# Build arguments:
#   BASE_IMAGE       a Debian bookworm image (default debian:bookworm-slim; the compose
#                    test imports one made by debootstrap: deploy/test_compose.py)
#   PIP_SOURCE       auto (default: the wheelhouse if deploy/wheelhouse/ holds wheels, else
#                    the index) | wheelhouse (no index at all: air-gapped builds) | index
#   TORCH_INDEX_URL  where the index build takes the CPU torch wheel from
# three.js: the wheel carries a copy of node_modules/three (setup.py). The build context
# takes it from the checkout's node_modules/ (`npm ci`, as `make serve` runs; only the
# three files the wheel needs pass .dockerignore); where the checkout has none, the build
# stage installs Debian's nodejs/npm and runs `npm ci` itself (that needs the npm registry).

ARG BASE_IMAGE=debian:bookworm-slim

# -- python: Debian's Python 3.11 ------------------------------------------------------------
FROM ${BASE_IMAGE} AS python
ENV DEBIAN_FRONTEND=noninteractive \
    LANG=C.UTF-8 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates \
 && rm -rf /var/lib/apt/lists/*

# -- deps: a virtualenv with every dependency (cached until pyproject.toml or the
# wheelhouse changes; the project's own code comes later) ----------------------------------
FROM python AS deps
ARG PIP_SOURCE=auto
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
COPY deploy/wheelhouse/ /wheelhouse/
COPY deploy/pip-install.sh /usr/local/bin/pip-install
COPY pyproject.toml /tmp/pyproject.toml
RUN python3 -m venv /opt/coachlab \
 && PIP_SOURCE="$PIP_SOURCE" TORCH_INDEX_URL="$TORCH_INDEX_URL" pip-install deps /tmp/pyproject.toml

# -- build: the project's wheel, three.js inside ----------------------------------------------
FROM deps AS build
WORKDIR /src
# Everything .dockerignore lets through: the packages, setup.py, pyproject.toml, README.md,
# package*.json and node_modules/three's three files (when the checkout has them).
COPY . /src
RUN if [ ! -f node_modules/three/build/three.module.js ]; then \
        apt-get update \
     && apt-get install -y --no-install-recommends nodejs npm \
     && npm ci --omit=dev --no-audit --no-fund; \
    fi \
 && /opt/coachlab/bin/pip wheel --no-deps --no-build-isolation --wheel-dir /dist . \
 && rm -rf build *.egg-info

# -- runtime ---------------------------------------------------------------------------------
FROM python AS runtime
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
        libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libglvnd0 \
 && rm -rf /var/lib/apt/lists/*
# The volumes' mount points, owned by the user: a fresh named volume takes their owner.
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/coachlab \
        --shell /usr/sbin/nologin coachlab \
 && mkdir -p /data/clips /models \
 && chown -R coachlab:coachlab /data /models
COPY --from=deps /opt/coachlab /opt/coachlab
COPY --from=build /dist/ /tmp/dist/
RUN /opt/coachlab/bin/pip install --no-index --no-deps /tmp/dist/*.whl && rm -rf /tmp/dist
ENV PATH=/opt/coachlab/bin:$PATH \
    MUJOCO_GL=egl \
    PYOPENGL_PLATFORM=egl \
    COACHLAB_HOST=0.0.0.0 \
    COACHLAB_PORT=8000 \
    COACHLAB_DATA_DIR=/data \
    COACHLAB_MODELS_DIR=/models
USER coachlab
WORKDIR /home/coachlab
EXPOSE 8000
# The API's health route: 200 only while the database takes a write (a rolled-back probe).
# The long start period covers the first start's pretraining into an empty models volume.
# (The workers serve no HTTP: docker-compose.yml gives them their own check.)
HEALTHCHECK --interval=10s --timeout=5s --start-period=30m --retries=3 \
    CMD python3 -c "import os, urllib.request as u; u.urlopen('http://127.0.0.1:%s/api/v1/health' % os.environ.get('COACHLAB_PORT', '8000'), timeout=4)" || exit 1
CMD ["coachlab", "serve", "--no-workers"]
