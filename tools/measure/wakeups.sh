#!/usr/bin/env bash
# Wake-ups (voluntary context switches), preemptions (involuntary ones) and CPU per second of each
# skind thread over a window of a scenario (253 cells): where the daemon's CPU goes.
#
#   cargo build --release --workspace --bins
#   tools/measure/wakeups.sh [data|event]              # 5 s of the idle scenario
#   tools/measure/wakeups.sh event 4.5 1.8             # paper-push from 4.5 s for 1.8 s (phase III)
#
# With a window, paper-push follows a 3 s idle warm-up (as in cpu.sh), and the window counts from
# skin-sim's launch.
source "$(dirname "$0")/common.sh"
MODE=${1:-event}
START=${2:-}
LENGTH=${3:-5}
# As in cpu.sh: the seam between the warm-up's skin-sim and the scenario's is no skin-silence fault.
export SKIN_SILENCE_MS=${SKIN_SILENCE_MS:-1000}
make_config 253
start_daemon "$MODE"
if [ -z "$START" ]; then
    scenario=idle; START=3; duration=9
else
    scenario=paper-push; duration=13
    "$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$ROOT/config/scenarios/idle.toml" \
        --rtde "127.0.0.1:$P_RTDE" --mode "$MODE" --duration 3 > /dev/null 2>&1
fi
"$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$ROOT/config/scenarios/$scenario.toml" \
    --rtde "127.0.0.1:$P_RTDE" --mode "$MODE" --duration "$duration" > /dev/null 2>&1 &
SIM=$!
snap() {
    for t in /proc/"$SKIND_PID"/task/*; do
        echo "$(cat "$t/comm") $(awk '/^voluntary_ctxt_switches/ {print $2}' "$t/status")" \
            "$(awk '/^nonvoluntary_ctxt_switches/ {print $2}' "$t/status") $(awk '{print $1}' "$t/schedstat")"
    done
}
sleep "$START"; before=$(snap); sleep "$LENGTH"; after=$(snap)
echo "thread wakeups_per_s preemptions_per_s cpu_pct ($MODE mode, $scenario, from $START s for $LENGTH s)"
paste <(echo "$before") <(echo "$after") |
    awk -v d="$LENGTH" '{printf "%s %.0f %.0f %.2f\n", $1, ($6-$2)/d, ($7-$3)/d, ($8-$4)/d/1e7}' |
    awk '$2 > 0 || $4 > 0'
wait "$SIM"
stop_daemon
