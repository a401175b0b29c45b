#!/usr/bin/env bash
# Builds swarm in release mode and runs its benchmarks (crates/swarm-bench), printing the
# tables and writing results.json / results.md (default: runs/bench-<unix time>/).
#
#   scripts/bench.sh                 # everything, about 3-5 minutes on 2 cores
#   scripts/bench.sh --quick         # a quarter of the samples and ticks, about 1-2 minutes
#   scripts/bench.sh --only latency,thesis --out /tmp/bench
#   scripts/bench.sh --ns 4,16 --mem-ns 16
#
# Sections: latency (swarm vs bare iceoryx2 vs Unix socket), scaling (lockstep ticks at
# N vehicle processes), thesis (real-time factor of configs/thesis/*.toml), memory (PSS
# during a run). Run it on an otherwise idle machine: every figure is wall-clock time.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins
exec target/release/swarm-bench --configs configs/thesis "$@"
