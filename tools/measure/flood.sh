#!/usr/bin/env bash
# A flood of junk datagrams at the skin port during paper-push's contact (253 cells): does the
# daemon keep its robot link and its control loop, count what it throws away, and keep the box's
# own frames?
#
#   cargo build --release --workspace --bins
#   tools/measure/flood.sh [MODE] [SOURCE] [SECONDS]
#       MODE    data | event (default data)
#       SOURCE  127.0.0.2: a foreign source (dropped by the source check, counted as foreign);
#               127.0.0.1: the box's own address (dropped as malformed) (default 127.0.0.2)
#       SECONDS how long the flood lasts, from 3.5 s of paper-push (default 6)
#   SIZE=1400 tools/measure/flood.sh ...   # datagram size [bytes] (default 200)
#   FLOODERS=2 tools/measure/flood.sh ...  # flooding processes (default 1)
#
# Each flooder is a Python process sending as fast as it can (about 400,000 datagrams a second
# here), on the same 2 cores as the daemon and both simulators. Printed: what was sent,
# the daemon's status at the end (counters, lateness, RTDE), and every warning or error the
# daemon and ur-sim logged.
source "$(dirname "$0")/common.sh"
MODE=${1:-data}
SOURCE=${2:-127.0.0.2}
SECONDS_FLOOD=${3:-6}
make_config 253
start_daemon "$MODE"
"$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$ROOT/config/scenarios/idle.toml" \
    --rtde "127.0.0.1:$P_RTDE" --mode "$MODE" --duration 3 > /dev/null 2>&1
"$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$ROOT/config/scenarios/paper-push.toml" \
    --rtde "127.0.0.1:$P_RTDE" --mode "$MODE" --duration 13 > "$WORK/skin-sim.json" 2>/dev/null &
SIM=$!
sleep 3.5
flood() {
python3 - "$P_LISTEN" "$SOURCE" "$SECONDS_FLOOD" "${SIZE:-200}" <<'PY'
import os, socket, sys, time
port, source, seconds, size = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind((source, 0))
junk, sent, end = os.urandom(size), 0, time.time() + seconds
while time.time() < end:
    for _ in range(100):
        try:
            s.sendto(junk, ("127.0.0.1", port))
            sent += 1
        except OSError:
            pass
print(f"flood: {sent} datagrams of {size} bytes from {source} in {seconds:.0f} s ({sent / seconds:.0f} per second)")
PY
}
FLOODS=()
for _ in $(seq "${FLOODERS:-1}"); do flood & FLOODS+=($!); done
wait "${FLOODS[@]}"
wait "$SIM"
"$BIN/skinctl" status --socket "$WORK/skind.sock"
echo "skin-sim: $(tail -1 "$WORK/skin-sim.json")"
stop_daemon
echo "--- daemon warnings and errors"
grep -E "WARN|ERROR" "$WORK/skind-$MODE.log" || true
echo "--- ur-sim warnings"
grep -E "WARN|ERROR" "$WORK/ur-sim.log" || true
