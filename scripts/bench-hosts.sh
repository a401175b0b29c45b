#!/usr/bin/env bash
# Figures of runs across hosts (docs/HOSTS.md), with hosts
# made on this machine as tests/hosts.rs makes them: network namespaces w (the world's),
# b and c joined to w by veth pairs, every process with a private tmpfs on /dev/shm.
# Needs root (ip netns). Prints, in one sitting, rounds taken in turn:
#
#   lockstep kinematic-5, three placements: every vehicle beside the world; ugv-3 and
#   ugv-4 on host b; all six vehicles on b and c. Per placement the median wall time of
#   `swarm run` (start-up included), the ticks, the wall time per tick and its excess over
#   the one-host run, and per host the input → reply time (world's send of a tick's input
#   to the vehicle's reply back beside the world) p50/p99 from hosts.json.
#   realtime kinematic-5 with ugv-3, ugv-4 on b: input → reply and the one-way input age
#   (one clock: the namespaces share it).
#
#   sudo scripts/bench-hosts.sh            # 5 rounds, about 2 minutes
#   ROUNDS=11 sudo scripts/bench-hosts.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${ROUNDS:-5}
[[ $(id -u) == 0 ]] || { echo "bench-hosts: needs root (ip netns)" >&2; exit 2; }
cargo build --release --features hosts
swarm=$PWD/target/release/swarm
out=${OUT:-$PWD/runs/bench-hosts-$(date +%s)}
mkdir -p "$out"
tag=swb$$
net=10.$((150 + $$ % 50))
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
    for n in w b c; do ip netns del "$tag$n" 2>/dev/null || true; done
}
trap cleanup EXIT
for n in w b c; do ip netns add "$tag$n"; ip -n "$tag$n" link set lo up; done
k=0
for h in b c; do
    k=$((k + 1))
    ip link add "${tag}w$h" type veth peer name "${tag}h$h"
    ip link set "${tag}w$h" netns "${tag}w"
    ip link set "${tag}h$h" netns "$tag$h"
    ip -n "${tag}w" addr add "$net.$k.1/24" dev "${tag}w$h"
    ip -n "$tag$h" addr add "$net.$k.2/24" dev "${tag}h$h"
    ip -n "${tag}w" link set "${tag}w$h" up
    ip -n "$tag$h" link set "${tag}h$h" up
done
in_ns() {
    local ns=$1
    shift
    ip netns exec "$tag$ns" unshare -m --propagation private \
        sh -c 'mount -t tmpfs -o size=512m bench /dev/shm && exec "$@"' sh "$@"
}
for h in b c; do
    i=$([[ $h == b ]] && echo 1 || echo 2)
    # (not through in_ns: a function in the background is a subshell, and its pid would not
    # be the agent's; ip, unshare and sh each exec the next, so this pid is)
    ip netns exec "$tag$h" unshare -m --propagation private \
        sh -c 'mount -t tmpfs -o size=512m bench /dev/shm && exec "$@"' sh \
        "$swarm" agent --name "$h" --listen "tcp/$net.$i.2:7447" --dir "$out/agent-$h" \
        >"$out/agent-$h.out" 2>"$out/agent-$h.err" &
    pids+=($!)
done
for h in b c; do
    for _ in $(seq 100); do grep -q listening "$out/agent-$h.out" 2>/dev/null && break; sleep 0.1; done
    grep -q listening "$out/agent-$h.out" || { echo "agent $h did not start:" >&2; cat "$out/agent-$h.err" >&2; exit 1; }
done
cat >"$out/two.toml" <<EOF
[[hosts]]
name = "b"
endpoint = "tcp/$net.1.2:7447"
vehicles = ["ugv-3", "ugv-4"]
EOF
cat >"$out/six.toml" <<EOF
[[hosts]]
name = "b"
endpoint = "tcp/$net.1.2:7447"
vehicles = ["ugv-0", "ugv-1", "ugv-2"]
[[hosts]]
name = "c"
endpoint = "tcp/$net.2.2:7447"
vehicles = ["uav-0", "ugv-3", "ugv-4"]
EOF
scenario=$PWD/configs/thesis/kinematic-5.toml
for r in $(seq "$ROUNDS"); do
    for p in one two six; do
        hosts=()
        [[ $p == one ]] || hosts=(--hosts "$out/$p.toml")
        t0=$(date +%s.%N)
        in_ns w "$swarm" run "$scenario" "${hosts[@]}" --out "$out/$p-$r" --no-record --no-plot -q 2>>"$out/$p.err"
        t1=$(date +%s.%N)
        echo "$t0 $t1" >"$out/$p-$r/wall.txt"
    done
done
in_ns w "$swarm" run "$scenario" --mode realtime --hosts "$out/two.toml" --out "$out/realtime" --no-record --no-plot -q 2>>"$out/realtime.err"
python3 - "$out" "$ROUNDS" <<'EOF'
import json, statistics, sys
out, rounds = sys.argv[1], int(sys.argv[2])
def load(p, r):
    d = f"{out}/{p}-{r}"
    t0, t1 = map(float, open(f"{d}/wall.txt").read().split())
    m = json.load(open(f"{d}/metrics.json"))
    try:
        h = json.load(open(f"{d}/hosts.json"))
    except FileNotFoundError:
        h = []
    assert m["success"], d
    return t1 - t0, m["ticks"], h
names = {"one": "all on the world's host", "two": "ugv-3, ugv-4 on host b", "six": "all 6 vehicles on b and c"}
base = None
print(f"lockstep kinematic-5, {rounds} rounds in turn, medians")
print(f"{'placement':28} {'wall s':>7} {'ticks':>6} {'ms/tick':>8} {'excess':>8}  input → reply per host (p50 / p99 ms)")
for p in ["one", "two", "six"]:
    runs = [load(p, r) for r in range(1, rounds + 1)]
    wall = statistics.median(w for w, _, _ in runs)
    ticks = runs[0][1]
    per = wall / ticks * 1e3
    if base is None:
        base = per
    hosts = {}
    for _, _, hs in runs:
        for h in hs:
            hosts.setdefault(h["host"], []).append(h["input_to_reply_us"])
    hs = "  ".join(
        f"{k}: {statistics.median(x['p50'] for x in v)/1e3:.2f} / {statistics.median(x['p99'] for x in v)/1e3:.2f}"
        for k, v in sorted(hosts.items())
    )
    print(f"{names[p]:28} {wall:7.2f} {ticks:6d} {per:8.3f} {per - base:+8.3f}  {hs}")
h = json.load(open(f"{out}/realtime/hosts.json"))
m = json.load(open(f"{out}/realtime/metrics.json"))
print(f"\nrealtime kinematic-5, ugv-3 and ugv-4 on host b: {m['end_reason']}, success {m['success']}, sim {m['sim_time_s']:.1f} s")
for x in h:
    a, o = x["input_to_reply_us"], x.get("one_way_same_clock_us") or {}
    print(f"  host {x['host']}: input → reply p50 {a['p50']/1e3:.2f} ms, p99 {a['p99']/1e3:.2f} ms, max {a['max']/1e3:.2f} ms (includes the wait for the vehicle's next 20 ms control step)")
    if o:
        print(f"  host {x['host']}: one-way input age (one clock) p50 {o['p50']/1e3:.3f} ms, p90 {o['p90']/1e3:.3f} ms, p99 {o['p99']/1e3:.3f} ms, max {o['max']/1e3:.2f} ms over {o['count']} inputs")
print(f"\n(runs in {out})")
EOF
