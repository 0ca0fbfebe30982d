#!/usr/bin/env bash
# Regenerate environment.lock from pyproject.toml (Python 3.11, pip-tools).
# The torch pin drops its "+cpu" local label so that `torch==2.13.0` resolves to whichever
# build the installer's indexes offer: the local CPU wheel here, the CUDA wheel on a GPU box.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install -q pip-tools
python3 -m piptools compile --quiet --extra dev --no-emit-find-links --no-emit-index-url \
    --strip-extras -c lock-constraints.txt -o environment.lock pyproject.toml
sed -i -e 's/^torch==\([0-9.]*\)+cpu/torch==\1/' environment.lock
sed -i -e '1i # Made by tools/lock.sh (pip-compile, then the torch pin stripped of "+cpu") for Python 3.11.' environment.lock
