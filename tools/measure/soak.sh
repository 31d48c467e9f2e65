#!/usr/bin/env bash
# A long run of one daemon against ur-sim: ROUNDS rounds of a scenario (paper-push by default),
# skin-sim started afresh each round (a box that reboots), alternating data and event mode through
# `skinctl mode`. Per round one JSON line (mode, the daemon's faults logged so far, overruns,
# resident memory, CPU of the round); at the end the daemon's counters. What it answers: does the
# daemon hold up for as long as a working session next to people (faults only where the skin
# really went away, no memory growth, no counter out of step).
#
#   cargo build --release --workspace --bins
#   tools/measure/soak.sh [ROUNDS] [SCENARIO]     # 90 rounds of paper-push: about 21 minutes
#
# Between rounds the skin is silent for about 0.3 s (skin-sim restarting), within the heartbeat
# timeout (500 ms) but beyond data mode's skin silence (100 ms): a data-mode round begins and
# ends with one skin-silence fault each (the daemon is in data mode while no skin-sim sends; it
# recovers once frames come), an event-mode round with none: one a round on average, all
# "skin silence". Any other fault is a finding.
source "$(dirname "$0")/common.sh"
ROUNDS=${1:-90}
SCENARIO=${2:-$ROOT/config/scenarios/paper-push.toml}
SECONDS_PER_ROUND=$(awk -F' *= *' '/^duration_s/ {print $2; exit}' "$SCENARIO")
make_config 253
start_daemon event
ctl() { "$BIN/skinctl" "$@" --config "$WORK/arm.toml"; }
rss_kb() { awk '/^VmRSS/ {print $2}' /proc/"$SKIND_PID"/status; }
cpu_ns() { cat /proc/"$SKIND_PID"/task/*/schedstat | awk '{s += $1} END {printf "%.0f", s}'; }
faults() { grep -c "supervisor: faulted" "$WORK/skind-event.log" || true; }
for round in $(seq 1 "$ROUNDS"); do
    mode=event; [ $((round % 2)) -eq 0 ] && mode=data
    ctl mode "$mode" > /dev/null
    c0=$(cpu_ns); t0=$(date +%s.%N)
    "$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$SCENARIO" --rtde "127.0.0.1:$P_RTDE" \
        --mode "$mode" --duration "$SECONDS_PER_ROUND" > "$WORK/skin-sim.json" 2> /dev/null
    c1=$(cpu_ns); t1=$(date +%s.%N)
    status=$(ctl status --json)
    python3 - "$round" "$mode" "$(faults)" "$(rss_kb)" "$c0" "$c1" "$t0" "$t1" "$status" "$WORK/skin-sim.json" <<'PY'
import json, sys
round_, mode, faults, rss, c0, c1, t0, t1, status, sim = sys.argv[1:]
s = json.loads(status)["status"]
sent = json.loads(open(sim).read().strip().splitlines()[-1])
print(json.dumps({"round": int(round_), "mode": mode, "faults_logged": int(faults), "rss_kb": int(rss),
    "cpu_pct": round(100 * (int(c1) - int(c0)) / 1e9 / (float(t1) - float(t0)), 2),
    "state": s["state"], "overruns": s["overruns"], "ticks": s["ticks"],
    "frames_sent": sent.get("frames"), "frames": sum(b["frames"] for b in s["boxes"]),
    "drops": sum(b["queue_drops"] for b in s["boxes"]), "malformed": sum(b["malformed"] for b in s["boxes"]),
    "contended_reads": s["rtde"].get("contended_reads"), "program_restarts": s["rtde"].get("program_restarts"),
    "lateness_p99_us": s["lateness_us"]["p99"], "lateness_max_us": s["lateness_us"]["max"]}))
PY
done
grep -o "supervisor: .*" "$WORK/skind-event.log" | sed 's/\x1b\[[0-9;]*m//g' | sort | uniq -c | sort -rn
stop_daemon
