#!/bin/sh
# The image build's pip step (Dockerfile, stage deps): where the wheels come from.
#   pip-install deps PYPROJECT    every runtime dependency of the project, plus the
#                                 PostgreSQL driver and what building the wheel needs
# PIP_SOURCE: wheelhouse (only /wheelhouse, no index: air-gapped), index (the package
# index, torch from TORCH_INDEX_URL, the CPU build), auto (wheelhouse if it has wheels).
set -eu
[ "$#" -eq 2 ] && [ "$1" = deps ] || { echo "usage: pip-install deps PYPROJECT" >&2; exit 2; }
pyproject="$2"
PIP=/opt/coachlab/bin/pip
source="${PIP_SOURCE:-auto}"
if [ "$source" = auto ]; then
    if ls /wheelhouse/*.whl >/dev/null 2>&1; then source=wheelhouse; else source=index; fi
fi
case "$source" in
    wheelhouse) set -- --no-index --find-links /wheelhouse ;;
    index) set -- --extra-index-url "${TORCH_INDEX_URL:?}" ;;
    *) echo "PIP_SOURCE must be auto, wheelhouse or index, not $source" >&2; exit 2 ;;
esac
# The wheelhouse's pins (the versions the checkout was tested with), where it has them.
[ -f /wheelhouse/constraints.txt ] && set -- "$@" --constraint /wheelhouse/constraints.txt
echo "pip-install: installing from the $source"
python3 - "$pyproject" > /tmp/requirements.txt <<'PY'
import sys, tomllib
deps = tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"]
print("\n".join([*deps, "psycopg[binary]>=3.1", "setuptools>=68", "wheel"]))
PY
"$PIP" install "$@" --requirement /tmp/requirements.txt
rm -f /tmp/requirements.txt
