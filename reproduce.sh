#!/usr/bin/env bash
# Reproduce the study end to end, or run the tests.
#
#   ./reproduce.sh [--profile smoke|cpu|paper] [--retrain] [--only STAGE]   run the pipeline
#                  [--backend process|ray] [--address ADDR]    training seeds and trials on Ray
#   ./reproduce.sh test [PYTEST_ARGS...]                                    run the test suite
#
# Both first make sure .venv matches environment.lock (created when missing or stale; the
# lock's hash is recorded inside the venv) and that mavca is installed in it (editable).
set -euo pipefail
# a relative --out-root means the caller's directory, not the repository's
export MAVCA_CALLER_CWD="$PWD"
cd "$(dirname "$0")"

PYTHON=${PYTHON:-python3}
VENV=.venv
STAMP="$VENV/.environment.lock.sha256"

setup_venv() {
    local want have=""
    want=$(sha256sum environment.lock | cut -d' ' -f1)
    [ -f "$STAMP" ] && have=$(cat "$STAMP")
    if [ ! -x "$VENV/bin/python" ] || [ "$want" != "$have" ]; then
        echo "[setup] creating $VENV from environment.lock (a few minutes, once)"
        rm -rf "$VENV"
        "$PYTHON" -m venv "$VENV"
        "$VENV/bin/python" -m pip install --quiet -r environment.lock
        "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
        echo "$want" > "$STAMP"
    elif ! "$VENV/bin/python" -c "import mavca" 2>/dev/null; then
        "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
    fi
}

setup_venv
export MPLBACKEND=Agg
if [ "${1:-}" = "test" ]; then
    shift
    exec "$VENV/bin/python" -m pytest "$@"
fi
exec "$VENV/bin/python" -m mavca.pipeline "$@"
