#!/usr/bin/env bash
# The fault matrix (docs/BENCHMARKS.md, "Fault matrix"): every fault of issue 21 injected while
# the arm moves under a held touch, REPS times each; detection, command zero, recovery and what
# the robot did, median and max, each aim met or not.
#
#   tools/measure/faults.sh [REPS] [IDS]     # REPS default 3; IDS e.g. 1,4,10b (default: all)
#
# Builds the release skind and tools/examples/fault_matrix.rs (fat LTO: minutes the first time), runs
# it (ur-sim and the daemon in one process over loopback; target/release/skind as a child for
# SIGKILL / SIGSTOP), prints the table and writes it, with one JSON line per trial, to
# $RESULTS (default target/measure/): faults-<UTC time>.md and .jsonl. Run as root, as the
# daemon runs: its control thread and RTDE link take SCHED_FIFO and lock memory.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
REPS=${1:-3}
IDS=${2:-}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
cargo build --release --manifest-path "$ROOT/Cargo.toml" -p skind --bin skind
cargo build --release --manifest-path "$ROOT/Cargo.toml" -p skind-tools --example fault_matrix
RESULTS=${RESULTS:-$CARGO_TARGET_DIR/measure}
mkdir -p "$RESULTS"
STAMP=$(date -u +%Y%m%dT%H%M%SZ)
TABLE=$RESULTS/faults-$STAMP.md
ARGS=(--reps "$REPS" --trials "$RESULTS/faults-$STAMP.jsonl")
[ -n "$IDS" ] && ARGS+=(--only "$IDS")
{
    echo "machine: $(nproc) cores, $(uname -r), $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
    echo "command: tools/measure/faults.sh $*"
    echo "started: $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    SKIND_BIN="$CARGO_TARGET_DIR/release/skind" "$CARGO_TARGET_DIR/release/examples/fault_matrix" "${ARGS[@]}"
} | tee "$TABLE"
echo "written: $TABLE and $RESULTS/faults-$STAMP.jsonl" >&2
