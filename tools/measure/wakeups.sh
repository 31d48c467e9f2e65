#!/usr/bin/env bash
# Wake-ups (voluntary context switches) and CPU per second of each skind thread, over 5 s of the
# idle scenario (253 cells): where an idle daemon's CPU goes.
#
#   cargo build --release --workspace --bins
#   tools/measure/wakeups.sh [data|event]
source "$(dirname "$0")/common.sh"
MODE=${1:-event}
make_config 253
start_daemon "$MODE"
"$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$ROOT/config/scenarios/idle.toml" \
    --rtde "127.0.0.1:$P_RTDE" --mode "$MODE" --duration 9 > /dev/null 2>&1 &
SIM=$!
sleep 3
snap() {
    for t in /proc/"$SKIND_PID"/task/*; do
        echo "$(cat "$t/comm") $(awk '/^voluntary_ctxt_switches/ {print $2}' "$t/status") $(awk '{print $1}' "$t/schedstat")"
    done
}
before=$(snap); sleep 5; after=$(snap)
echo "thread wakeups_per_s cpu_pct ($MODE mode, idle scenario)"
paste <(echo "$before") <(echo "$after") | awk '{printf "%s %.0f %.2f\n", $1, ($5-$2)/5, ($6-$3)/5e7}'
wait "$SIM"
stop_daemon
