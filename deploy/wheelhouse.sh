#!/usr/bin/env bash
# Fill deploy/wheelhouse/ with every wheel the image installs, so `docker build` needs no
# package index (air-gapped labs, TLS-intercepting proxies): run it where pip works
# (this uses the host's pip configuration: its index, certificates and local wheels).
#
#   deploy/wheelhouse.sh [PYTHON]      # default: .venv/bin/python if present, else python3
#   docker build --build-arg PIP_SOURCE=wheelhouse -t coachlab:latest .
#
# The versions are pinned to the ones installed in PYTHON's environment (its `pip
# freeze`, written to deploy/wheelhouse/constraints.txt, which the build then uses too),
# so the image runs what the checkout was tested with. Wheels only, for CPython 3.11 on
# glibc 2.36 x86_64 (Debian bookworm, the image's base).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${1:-}"
if [ -z "$PYTHON" ]; then
    if [ -x .venv/bin/python ]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
OUT=deploy/wheelhouse
mkdir -p "$OUT"

# The runtime requirements: pyproject's dependencies, the PostgreSQL driver the stack
# uses (a dev extra of the project), and what building the project's wheel needs.
"$PYTHON" - "$OUT/requirements.txt" <<'PY'
import sys, tomllib
deps = tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]
with open(sys.argv[1], "w") as f:
    f.write("\n".join([*deps, "psycopg[binary]>=3.1", "setuptools>=68", "wheel"]) + "\n")
PY
# Pins: the environment's own versions (the checkout's editable install left out).
"$PYTHON" -m pip freeze --exclude-editable --all > "$OUT/constraints.txt.new"
mv "$OUT/constraints.txt.new" "$OUT/constraints.txt"

# On a CPython 3.11 Linux x86_64 host pip's own tags fit the image; elsewhere name the
# image's (glibc 2.36 takes any manylinux wheel up to 2_36).
target=()
if ! "$PYTHON" -c 'import sys, platform; sys.exit(not (sys.version_info[:2] == (3, 11) and sys.platform == "linux" and platform.machine() == "x86_64"))'; then
    target=(--python-version 3.11 --implementation cp --abi cp311 --abi abi3 --abi none)
    for glibc in 36 35 34 33 32 31 30 29 28 27 26 25 24 17; do
        target+=(--platform "manylinux_2_${glibc}_x86_64")
    done
    target+=(--platform manylinux2014_x86_64 --platform linux_x86_64 --platform any)
fi
"$PYTHON" -m pip download --quiet --dest "$OUT" --only-binary=:all: "${target[@]}" \
    -r "$OUT/requirements.txt" -c "$OUT/constraints.txt"
echo "wheelhouse: $(find "$OUT" -name '*.whl' | wc -l) wheels, $(du -sh "$OUT" | cut -f1) in $OUT"
