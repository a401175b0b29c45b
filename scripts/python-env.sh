#!/usr/bin/env bash
# Sets up the Python environment of the Python controllers (python/examples/,
# configs/controllers/python-goto-slot.toml, tests/python.rs): a virtual environment
# .venv in the repository root with iceoryx2's Python bindings and swarm's own package
# `swarm_vehicle` (python/, installed editable: `pip install -e ./python`, so the
# repository's python/swarm_vehicle.py is what imports), and the reader of the tests of
# run.mcap (tests/recording.rs): the `mcap` package, an independent implementation of
# the format.
#
#   bash scripts/python-env.sh            # PYTHON=python3.12 bash scripts/python-env.sh
#
# Idempotent: an existing .venv is kept, and iceoryx2 is installed only when the
# version below is not already there. Needs Python ≥ 3.11 (tomllib) with venv, and
# access to the package index (or a pip configured for a mirror). Safe to start several
# times at once (the tests' binaries do): one runs at a time, under a lock on .venv.lock.
set -euo pipefail
cd "$(dirname "$0")/.."

if command -v flock >/dev/null; then
    exec 9>.venv.lock
    flock -w 900 9 || { echo "python-env: waited 15 min for .venv.lock (another setup holds it)" >&2; exit 1; }
fi

IOX2_VERSION=0.10.0
MCAP_VERSION=1.6.0
PYTHON=${PYTHON:-python3}
VENV=.venv

if [[ -x "$VENV/bin/python" ]]; then
    echo "python-env: $VENV exists ($("$VENV/bin/python" --version 2>&1)), kept"
else
    "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' || {
        echo "python-env: $PYTHON is $("$PYTHON" --version 2>&1); Python 3.11 or newer is needed (tomllib)" >&2
        exit 1
    }
    echo "python-env: creating $VENV with $("$PYTHON" --version 2>&1)"
    "$PYTHON" -m venv "$VENV"
fi

have=$("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("iceoryx2"))' 2>/dev/null || true)
if [[ "$have" == "$IOX2_VERSION" ]]; then
    echo "python-env: iceoryx2 $IOX2_VERSION already installed in $VENV"
else
    echo "python-env: installing iceoryx2==$IOX2_VERSION into $VENV${have:+ (had $have)}"
    "$VENV/bin/python" -m pip install --disable-pip-version-check --quiet "iceoryx2==$IOX2_VERSION"
fi

"$VENV/bin/python" -c 'import iceoryx2' || {
    echo "python-env: iceoryx2 does not import in $VENV" >&2
    exit 1
}
# swarm's package, editable: installed once, then the repository's python/ is what imports
where=$("$VENV/bin/python" -c 'import swarm_vehicle, os; print(os.path.dirname(os.path.realpath(swarm_vehicle.__file__)))' 2>/dev/null || true)
if [[ "$where" != "$(realpath python)" ]]; then
    echo "python-env: installing swarm_vehicle (pip install -e ./python) into $VENV"
    "$VENV/bin/python" -m pip install --disable-pip-version-check --quiet -e ./python
fi
(cd /tmp && "$OLDPWD/$VENV/bin/python" -c 'import swarm_vehicle') || {
    echo "python-env: swarm_vehicle does not import in $VENV" >&2
    exit 1
}
have=$("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("mcap"))' 2>/dev/null || true)
if [[ "$have" != "$MCAP_VERSION" ]]; then
    echo "python-env: installing mcap==$MCAP_VERSION into $VENV${have:+ (had $have)}"
    "$VENV/bin/python" -m pip install --disable-pip-version-check --quiet "mcap==$MCAP_VERSION"
fi
"$VENV/bin/python" -c 'import mcap.reader' || {
    echo "python-env: mcap does not import in $VENV" >&2
    exit 1
}
echo "python-env: ready: $VENV/bin/python imports iceoryx2 $IOX2_VERSION, swarm_vehicle and mcap $MCAP_VERSION"
