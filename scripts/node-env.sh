#!/usr/bin/env bash
# Sets up the independent readers of tests/js/ (tests/live_view.rs, tests/recording.rs):
# the official Foxglove WebSocket client (@foxglove/ws-protocol), the MCAP reader
# (@mcap/core, @mcap/support) and Foxglove's JSON Schemas (@foxglove/schemas), at the
# versions of tests/js/package-lock.json, into tests/js/node_modules.
#
#   bash scripts/node-env.sh
#
# Idempotent: nothing is installed when node_modules was made from the same lock file.
# Needs Node.js ≥ 18 with npm, and access to the npm registry (or an npm configured for
# a mirror). Safe to start several times at once: one runs at a time, under a lock.
set -euo pipefail
cd "$(dirname "$0")/../tests/js"

for tool in node npm; do
    command -v "$tool" >/dev/null || {
        echo "node-env: $tool is not on PATH; install Node.js ≥ 18 with npm (Debian: apt-get install nodejs npm)" >&2
        exit 1
    }
done
if command -v flock >/dev/null; then
    exec 9>.node-env.lock
    flock -w 900 9 || { echo "node-env: waited 15 min for tests/js/.node-env.lock" >&2; exit 1; }
fi
want=$(sha256sum package-lock.json | cut -d' ' -f1)
if [[ -f node_modules/.swarm-lock-sha256 && "$(cat node_modules/.swarm-lock-sha256)" == "$want" ]]; then
    echo "node-env: tests/js/node_modules is up to date"
    exit 0
fi
echo "node-env: npm ci in tests/js ($(node --version), npm $(npm --version))"
npm ci --no-audit --no-fund --loglevel=error
node -e 'import("@foxglove/ws-protocol").then(() => import("@mcap/core")).then(() => import("@mcap/support")).then(() => import("@foxglove/schemas/jsonschema.js")).then(() => import("ajv")).then(() => import("ws"))' || {
    echo "node-env: the readers do not import in tests/js/node_modules" >&2
    exit 1
}
echo "$want" > node_modules/.swarm-lock-sha256
echo "node-env: ready: tests/js/node_modules"
