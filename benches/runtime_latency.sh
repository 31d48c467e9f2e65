#!/bin/sh
# Wake-up lateness of the skind control loop against cyclictest's floor, idle and with a busy
# loop on the other core, in one run. Output: one JSON line per measurement.
#
#   benches/runtime_latency.sh [SECONDS=60] [CORE=1] [LOAD_CORE=0]
#
# Needs root (SCHED_FIFO, mlockall) and cyclictest (Debian: apt-get install rt-tests).
set -eu
S=${1:-60}
CORE=${2:-1}
LOAD_CORE=${3:-0}
PRIO=80
BIN=target/release/examples/runtime_latency
cargo build --release --example runtime_latency >&2

cyclic() { # label
    out=$(mktemp)
    cyclictest -m -q -t1 -p$PRIO -a"$CORE" -i2000 -D"${S}s" -h10000 >"$out"
    python3 - "$1" "$out" <<'PY'
import json, math, sys
label, path = sys.argv[1], sys.argv[2]
hist, overflow, mx = [], 0, 0
for line in open(path):
    if line.startswith("# Histogram Overflows:"):
        overflow = int(line.split(":")[1].split()[0])
    elif line.startswith("# Max Latencies:"):
        mx = int(line.split(":")[1].split()[0])
    elif line[:1].isdigit():
        us, n = line.split()[:2]
        hist.append((int(us), int(n)))
total = sum(n for _, n in hist) + overflow
def q(p):
    rank, seen = max(1, math.ceil(p * total)), 0
    for us, n in hist:
        seen += n
        if seen >= rank:
            return us
    return "> 10000"
late = sum(n for us, n in hist if us > 2000) + overflow
print(json.dumps({"label": label, "samples": total, "late_over_period": late,
                  "lateness_us": {"p50": q(0.5), "p99": q(0.99), "p99_9": q(0.999), "max": mx}}))
PY
    rm -f "$out"
}

load_on() { taskset -c "$LOAD_CORE" sh -c 'while :; do :; done' & LOAD_PID=$!; }
load_off() { kill "$LOAD_PID"; wait "$LOAD_PID" 2>/dev/null || true; }

cyclic "cyclictest idle"
$BIN --seconds "$S" --core "$CORE" --priority $PRIO --label "skind idle"
load_on
cyclic "cyclictest load"
$BIN --seconds "$S" --core "$CORE" --priority $PRIO --label "skind load"
load_off
