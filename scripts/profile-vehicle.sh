#!/usr/bin/env bash
# Runs one vehicle of a swarm run under `perf record` and makes a flame graph of it.
#
#   scripts/profile-vehicle.sh VEHICLE [SCENARIO] [-- more `swarm run` options]
#   scripts/profile-vehicle.sh ugv-2
#   scripts/profile-vehicle.sh uav-0 configs/thesis/kinematic-5-obstacles.toml -- --mode realtime
#
# Needs: perf (linux-tools / linux-perf), and for the SVG either inferno
# (`cargo install inferno`: inferno-collapse-perf, inferno-flamegraph) or Brendan Gregg's
# FlameGraph scripts (stackcollapse-perf.pl, flamegraph.pl in PATH or in $FLAMEGRAPH_DIR).
# Writes runs/perf-<vehicle>-<time>/: the run's results, perf.data, perf.folded and
# flamegraph.svg. Without a flame graph tool it stops after perf.data and says so.
# The vehicle is started as `perf record … -- swarm vehicle …` by the supervisor
# (SWARM_VEHICLE_WRAPPER); every other process runs as usual.
set -euo pipefail

if [[ $# -lt 1 || "$1" == -h || "$1" == --help ]]; then
    sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
vehicle=$1
shift
scenario=()
if [[ $# -gt 0 && "$1" != -- ]]; then
    scenario=("$1")
    shift
fi
[[ $# -gt 0 && "$1" == -- ]] && shift
extra=("$@")

cd "$(dirname "$0")/.."
missing=()
command -v perf >/dev/null 2>&1 || missing+=("perf (apt-get install linux-perf, or linux-tools-\$(uname -r))")
collapse=() flame=()
if command -v inferno-collapse-perf >/dev/null 2>&1 && command -v inferno-flamegraph >/dev/null 2>&1; then
    collapse=(inferno-collapse-perf) flame=(inferno-flamegraph)
else
    for d in "${FLAMEGRAPH_DIR:-}" ""; do
        c="${d:+$d/}stackcollapse-perf.pl" f="${d:+$d/}flamegraph.pl"
        if command -v "$c" >/dev/null 2>&1 && command -v "$f" >/dev/null 2>&1; then
            collapse=("$c") flame=("$f")
            break
        fi
    done
fi
[[ ${#flame[@]} -eq 0 ]] && missing+=("a flame graph tool: inferno (cargo install inferno) or FlameGraph's stackcollapse-perf.pl + flamegraph.pl (set FLAMEGRAPH_DIR)")
if ! command -v perf >/dev/null 2>&1; then
    echo "profile-vehicle: missing: ${missing[*]}" >&2
    exit 1
fi
if ! perf record -q -o /dev/null -- true >/dev/null 2>&1; then
    echo "profile-vehicle: perf cannot record here (perf_event_paranoid is $(cat /proc/sys/kernel/perf_event_paranoid 2>/dev/null || echo '?');" \
        "try: sudo sysctl kernel.perf_event_paranoid=1, or run as root)" >&2
    exit 1
fi

cargo build --release --quiet
out="runs/perf-$vehicle-$(date +%Y%m%d-%H%M%S)"
mkdir -p "$out"
data="$PWD/$out/perf.data"
echo "profile-vehicle: running $vehicle under perf record (results in $out)"
SWARM_VEHICLE_WRAPPER="$vehicle:perf record -q -F 1999 -g --call-graph dwarf,16384 -o $data --" \
    ./target/release/swarm run "${scenario[@]}" --out "$out" "${extra[@]}"
[[ -s "$data" ]] || { echo "profile-vehicle: perf wrote no data (is $vehicle a vehicle of this scenario?)" >&2; exit 1; }
if [[ ${#flame[@]} -eq 0 ]]; then
    echo "profile-vehicle: wrote $data (read it with: perf report -i $data)"
    echo "profile-vehicle: no flame graph: missing ${missing[*]}" >&2
    exit 0
fi
perf script -i "$data" 2>/dev/null | "${collapse[@]}" >"$out/perf.folded"
"${flame[@]}" --title "swarm $vehicle" "$out/perf.folded" >"$out/flamegraph.svg"
echo "profile-vehicle: flame graph in $out/flamegraph.svg (perf report -i $data for the rest)"
