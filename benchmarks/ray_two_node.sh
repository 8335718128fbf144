#!/usr/bin/env bash
# A real two-node Ray cluster on this machine: a head node and a second node (each its own temp
# folder, 1 CPU, a 200 MB object store, 127.0.0.1 only, no dashboard), a sweep of 4 tiny trials
# through `enclose sweep --address`, a check that the trials ran on both nodes, then both nodes
# stopped. Each node runs in its own process group, which is what is stopped: other Ray
# instances on the machine are left alone (no `ray stop`, which stops every Ray of the user).
#
#   bash benchmarks/ray_two_node.sh [OUT]        # needs: pip install -e ".[ray]"
#
# Exit 0 when all 4 trials finished and used 2 distinct node ids. Bounded: the sweep gets
# ${SWEEP_TIMEOUT:-900} s, each `ray start` 120 s.
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=${VENV:-.venv}/bin
OUT=${1:-$(mktemp -d /tmp/enclose-sweep.XXXXXX)}
HEAD_TMP=$(mktemp -d /tmp/enclose-rayh.XXXXXX)
NODE_TMP=$(mktemp -d /tmp/enclose-rayn.XXXXXX)
PORT=$("$BIN/python" -c "import socket; s=socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
export RAY_USAGE_STATS_ENABLED=0
# Ray on Linux rewrites 127.0.0.1 to the machine's routable address (services.resolve_ip_for_localhost)
# unless this switch is off; with it off, `ray start --address` refuses to add a node (a guard for
# Windows and macOS). So the head, the sweep and the checks run with it off (everything on
# 127.0.0.1), and the second node is started by `ray start` with only that rewrite disabled.
export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0
# a throwaway cluster on 127.0.0.1 only: no token (Ray 2.60 otherwise turns token auth on by itself)
export RAY_AUTH_MODE=disabled
SECOND_NODE_START='import sys, ray._private.services as s; s.resolve_ip_for_localhost = lambda h: h
from ray.scripts.scripts import main; sys.argv[0] = "ray"; main()'
COMMON=(--node-ip-address 127.0.0.1 --num-cpus 1 --object-store-memory 200000000 --disable-usage-stats --block)
pids=()

stop_nodes() {
    for pg in "${pids[@]}"; do kill -TERM -- "-$pg" 2>/dev/null; done
    sleep 3
    for pg in "${pids[@]}"; do kill -KILL -- "-$pg" 2>/dev/null; done
    # a Ray process that left the group is still found by its temp folder on its command line
    for d in "$HEAD_TMP" "$NODE_TMP"; do
        for p in $(pgrep -f -- "$d" 2>/dev/null); do kill -KILL "$p" 2>/dev/null; done
    done
    left=$(pgrep -f -- "$HEAD_TMP|$NODE_TMP" | wc -l)
    echo "ray_two_node: nodes stopped ($left processes left)"
    rm -rf "$HEAD_TMP" "$NODE_TMP"
}
trap stop_nodes EXIT
trap 'exit 1' INT TERM

wait_nodes() {  # until the cluster reports $1 alive nodes, at most 120 s
    for _ in $(seq 60); do
        n=$("$BIN/python" - "$PORT" <<'PY' 2>/dev/null
import sys, ray
ray.init(address=f"127.0.0.1:{sys.argv[1]}", log_to_driver=False, logging_level="ERROR")
print(sum(1 for n in ray.nodes() if n["Alive"]))
ray.shutdown()
PY
)
        [ "${n:-0}" -ge "$1" ] && return 0
        sleep 2
    done
    echo "ray_two_node: the cluster did not reach $1 nodes in 120 s" >&2
    return 1
}

setsid "$BIN/ray" start --head --port "$PORT" --include-dashboard false --temp-dir "$HEAD_TMP" "${COMMON[@]}" \
    > "$HEAD_TMP.log" 2>&1 &
pids+=($!)
wait_nodes 1 || exit 1
RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=1 setsid "$BIN/python" -c "$SECOND_NODE_START" start --address "127.0.0.1:$PORT" --temp-dir "$NODE_TMP" "${COMMON[@]}" > "$NODE_TMP.log" 2>&1 &
pids+=($!)
wait_nodes 2 || exit 1
echo "ray_two_node: head 127.0.0.1:$PORT and a second node are up; sweep into $OUT"

start=$(date +%s)
timeout "${SWEEP_TIMEOUT:-900}" "$BIN/enclose" sweep benchmarks/ray/tiny_sweep.yml --out "$OUT" \
    --address "127.0.0.1:$PORT" > "$OUT.log" 2>&1
rc=$?
echo "ray_two_node: sweep exit $rc in $(( $(date +%s) - start )) s (log $OUT.log)"
[ $rc -eq 0 ] || exit 1
"$BIN/python" - "$OUT" <<'PY'
import csv, json, sys
from pathlib import Path
out = Path(sys.argv[1])
rows = list(csv.DictReader(open(out / "summary.csv")))
done = [r for r in rows if r["status"] == "done"]
nodes = {json.loads((Path(r["run"]) / "node.json").read_text())[-1]["node_id"] for r in done}
print(f"ray_two_node: {len(done)}/{len(rows)} trials done on {len(nodes)} distinct nodes:")
for r in rows:
    print(f"  {r['trial']}  seed {r['seed']}  lr {r['algo_kwargs.learning_rate']}  node {r['node_id'][:12]}")
sys.exit(0 if len(done) == 4 == len(rows) and len(nodes) == 2 else 1)
PY
