#!/usr/bin/env bash
# Control-thread wake-up lateness p50/p99/p99.9/max (skinctl status --json) over a long run,
# with and without a busy loop on the other core.
#
#   cargo build --release --workspace --bins
#   tools/measure/lateness.sh SECONDS [MODE]     # MODE data (default) or event
#
# skin-sim streams the idle scenario (253 cells) to skind in MODE; ur-sim plays the arm. The
# "loaded" run adds one busy loop pinned to every core but the control thread's ([runtime].core
# of the config, 1 in the example).
source "$(dirname "$0")/common.sh"
SECONDS_RUN=${1:-600}
MODE=${2:-data}
make_config 253
for load in none busy-loop; do
    LOAD_PID=
    if [ "$load" = busy-loop ]; then
        taskset -c 0 bash -c 'while :; do :; done' &
        LOAD_PID=$!
    fi
    start_daemon "$MODE"
    "$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$ROOT/config/scenarios/idle.toml" --mode "$MODE" \
        --rtde "127.0.0.1:$P_RTDE" --duration "$SECONDS_RUN" > "$WORK/skin-sim.json" 2>/dev/null
    s=$("$BIN/skinctl" status --json --config "$WORK/arm.toml")
    python3 -c 'import json,sys; s=json.loads(sys.argv[1])["status"]; print(json.dumps({"load": sys.argv[2], "mode": s["mode"], "seconds": s["uptime_s"], "ticks": s["ticks"], "overruns": s["overruns"], "lateness_us": s["lateness_us"], "compute_us": s["compute_us"]}))' "$s" "$load"
    stop_daemon
    if [ -n "$LOAD_PID" ]; then kill "$LOAD_PID"; wait "$LOAD_PID" 2>/dev/null || true; fi
done
grep -h "control thread" "$WORK"/skind-*.log | head -3 >&2 || true
