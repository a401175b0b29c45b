#!/usr/bin/env bash
# The long reliability loops of docs/USAGE.md's "Reliability and security": SIGKILL of each
# kind of process at a random moment (supervisor, world, a vehicle), runs in a row and
# runs at once; after each, no process and no file of the run may be left, and the
# lockstep results must be identical. Prints the figures; exits 1 on the first defect.
#
#   scripts/reliability.sh                         # 50 kills per kind, 100 in a row, 8 at once
#   scripts/reliability.sh --kills 3 --row 3 --parallel 2    # the short version CI runs
#
# Needs a built target/release/swarm (cargo build --release) and python3.
set -euo pipefail
cd "$(dirname "$0")/.."
kills=50 row=100 parallel=8
while [[ $# -gt 0 ]]; do
    case "$1" in
        --kills) kills=$2; shift 2 ;;
        --row) row=$2; shift 2 ;;
        --parallel) parallel=$2; shift 2 ;;
        -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "reliability: unknown option $1" >&2; exit 2 ;;
    esac
done
swarm=target/release/swarm
[[ -x $swarm ]] || { echo "reliability: build first: cargo build --release" >&2; exit 2; }
work=$(mktemp -d /tmp/swarm-reliability.XXXXXX)
trap 'rm -rf "$work"' EXIT
root=/dev/shm/swarm-$(id -u)

fail() { echo "reliability: FAILED: $*" >&2; exit 1; }

# Files of supervisor pid $1's runs, in /dev/shm and in this user's root, and its cgroups
# (CPU budgets) anywhere under /sys/fs/cgroup.
residue() {
    { ls /dev/shm 2>/dev/null | grep "^swarm_$1_" || true; ls "$root" 2>/dev/null | grep "^swarm_$1_" || true
      find /sys/fs/cgroup -maxdepth 6 -type d -name "swarm_$1_*cpu" 2>/dev/null || true; } | wc -l
}

# The kill trials give the UGVs CPU budgets (cgroups) where this machine can.
killed=tests/data/short.toml
if [[ -w /sys/fs/cgroup/cpu ]] || grep -qw cpu /sys/fs/cgroup/cgroup.controllers 2>/dev/null; then
    killed=tests/data/short-cpu.toml
fi

# Processes whose parent chain started at supervisor pid $1 (by the prefix in their args).
survivors() { pgrep -f -- "--prefix swarm_$1_" | wc -l || true; }

# Waits up to $2 s for supervisor $1's processes and files to be gone; prints the time.
wait_clean() {
    local t0 now
    t0=$(date +%s.%N)
    while true; do
        if [[ $(survivors "$1") -eq 0 && $(residue "$1") -eq 0 ]]; then
            now=$(date +%s.%N); python3 -c "print(f'{$now - $t0:.2f}')"; return 0
        fi
        now=$(date +%s.%N)
        if python3 -c "import sys; sys.exit(0 if $now - $t0 > $2 else 1)"; then return 1; fi
        sleep 0.05
    done
}

kill_trials() {
    local kind=$1 worst=0 t
    for i in $(seq "$kills"); do
        "$swarm" run "$killed" --mode realtime -q --out "$work/kill-$kind-$i" >/dev/null 2>&1 &
        local sup=$!
        sleep "$(python3 -c "import random; print(round(random.uniform(0.3, 2.0), 2))")"
        case $kind in
            supervisor) kill -KILL "$sup" ;;
            world) pkill -KILL -f -- "world --prefix swarm_${sup}_" || true ;;
            vehicle) pkill -KILL -f -- "vehicle ugv-$((RANDOM % 2)) --prefix swarm_${sup}_" || true ;;
        esac
        wait "$sup" 2>/dev/null || true
        t=$(wait_clean "$sup" 10) || fail "$kind kill $i: $(survivors "$sup") processes and $(residue "$sup") files left"
        worst=$(python3 -c "print(max($worst, $t))")
    done
    echo "SIGKILL of the $kind ($killed): $kills of $kills trials left no process, no file and no cgroup (clean within ${worst} s at worst)"
}

kill_trials supervisor
kill_trials world
kill_trials vehicle

# Runs in a row: identical results, nothing left.
first=""
for i in $(seq "$row"); do
    "$swarm" run tests/data/short.toml -q --out "$work/row-$i" >/dev/null 2>&1 || fail "run $i in a row failed"
    d=$(python3 -c "import json; m=json.load(open('$work/row-$i/metrics.json')); print(m['state_digest'])")
    [[ -z $first ]] && first=$d
    [[ $d == "$first" ]] || fail "run $i in a row differs: $d vs $first"
    rm -rf "$work/row-$i"
done
left=$(ls /dev/shm "$root" 2>/dev/null | grep -c "^swarm_" || true)
cgroups=$(find /sys/fs/cgroup -maxdepth 6 -type d -name 'swarm_*cpu' 2>/dev/null | wc -l)
[[ $cgroups -eq 0 ]] || fail "$cgroups cgroups of runs left under /sys/fs/cgroup"
echo "runs in a row: $row of $row identical (state digest $first), $left files of any run left in /dev/shm"

# Runs at once.
pids=()
for i in $(seq "$parallel"); do
    "$swarm" run tests/data/short.toml -q --out "$work/par-$i" >/dev/null 2>&1 &
    pids+=($!)
done
for p in "${pids[@]}"; do wait "$p" || fail "a run of $parallel at once failed"; done
for i in $(seq "$parallel"); do
    d=$(python3 -c "import json; m=json.load(open('$work/par-$i/metrics.json')); print(m['state_digest'])")
    [[ $d == "$first" ]] || fail "run $i of $parallel at once differs: $d vs $first"
done
for p in "${pids[@]}"; do [[ $(residue "$p") -eq 0 ]] || fail "run of supervisor $p left files"; done
echo "runs at once: $parallel of $parallel identical to the runs in a row, no file left"
echo "reliability: 0 failed"
