#!/usr/bin/env bash
# CPU of the whole skind process (every thread, user+sys, per second of wall time) per phase of
# paper-push, data mode vs event mode: the first paper's Table II.
#
#   cargo build --release --workspace --bins
#   tools/measure/cpu.sh [CELLS]        # CELLS = 253 (default, the example's table) or e.g. 1260
#
# CPU time is the sum of the first field of /proc/<pid>/task/*/schedstat (ns on CPU, every
# thread; the same quantity as utime+stime of /proc/<pid>/stat at ns instead of 10 ms
# resolution), read at the scenario's phase boundaries. The scenario clock starts when skin-sim
# is launched (it waits for its first RTDE q, a few ms), after a 3 s idle warm-up that brings the
# daemon to Active. ur-sim and skin-sim are not counted. The JSON line also carries, per phase,
# the control thread's own CPU (its wake-ups included) and every thread's (`threads_pct`, by
# name: skind = the tokio workers with the skin ingress, skind-control, skind-rtde), with
# COMPUTE=1 the summed compute time of its ticks (the controller's work alone, read through
# skinctl at each boundary: those status
# requests then add to the daemon's CPU, so the CPU table comes from a run without), and the
# daemon's status at the end.
#
#   COMPUTE=1 tools/measure/cpu.sh [CELLS]
#   MODES=data tools/measure/cpu.sh     # one mode only (default: data event)
source "$(dirname "$0")/common.sh"
CELLS=${1:-253}
# Between the warm-up's skin-sim and the scenario's no frame comes for more than 100 ms (one process
# ends, the next starts and waits for its first RTDE q): with the example's 100 ms that was a
# skin-silence fault in data mode at the scenario's start, and phase I measured a recovery. A
# longer limit keeps the daemon Active through the seam; it changes no work per tick. The JSON
# line's status carries the faults since the start (none expected).
export SKIN_SILENCE_MS=${SKIN_SILENCE_MS:-1000}
make_config "$CELLS"
for mode in ${MODES:-data event}; do
    start_daemon "$mode"
    # Warm-up: the daemon becomes Active on the first skin traffic (missed heartbeats until then,
    # then the recovery's settle time); paper-push's phase I should measure an idle daemon, not
    # its start. The second skin-sim follows within the heartbeat timeout.
    "$BIN/skin-sim" --config "$WORK/arm.toml" --scenario "$ROOT/config/scenarios/idle.toml" \
        --rtde "127.0.0.1:$P_RTDE" --mode "$mode" --duration 3 > /dev/null 2>&1
    python3 - "$SKIND_PID" "$mode" "$CELLS" "$BIN" "$WORK" "$P_RTDE" "$ROOT" <<'PY'
import glob, json, os, subprocess, sys, time
pid, mode, cells, bin_, work, rtde, root = sys.argv[1:]
phases = [("I", 0.0, 2.0), ("II", 2.0, 4.1), ("III", 4.1, 6.4), ("IV", 6.4, 8.9), ("V", 8.9, 9.6), ("VI", 9.6, 13.0)]
def cpu_ns(thread=None):
    t = 0
    for d in glob.glob(f"/proc/{pid}/task/*"):
        try:
            if thread is None or open(d + "/comm").read().strip() == thread:
                t += int(open(d + "/schedstat").read().split()[0])
        except OSError:
            pass
    return t
def per_thread_ns():
    # CPU per thread name (the tokio workers share the name "skind"), for the per-phase split,
    # and the times each was scheduled in (schedstat's third field: its wake-ups, near enough).
    out, runs = {}, {}
    for d in glob.glob(f"/proc/{pid}/task/*"):
        try:
            name = open(d + "/comm").read().strip()
            f = open(d + "/schedstat").read().split()
            out[name] = out.get(name, 0) + int(f[0])
            runs[name] = runs.get(name, 0) + int(f[2])
        except OSError:
            pass
    return out, runs
def compute_us():
    # The control loop's summed tick compute time (no wake-ups), from the control socket; only
    # with COMPUTE=1, since each status request costs the daemon CPU of its own.
    if os.environ.get("COMPUTE") != "1":
        return float("nan")
    r = subprocess.run([f"{bin_}/skinctl", "status", "--json", "--config", f"{work}/arm.toml"], capture_output=True, text=True)
    try:
        return json.loads(r.stdout)["status"]["compute_total_us"]
    except (ValueError, KeyError, TypeError):
        return float("nan")
def stat_ticks():
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return int(f[11]) + int(f[12])
sim = subprocess.Popen([f"{bin_}/skin-sim", "--config", f"{work}/arm.toml", "--scenario",
    f"{root}/config/scenarios/paper-push.toml", "--rtde", f"127.0.0.1:{rtde}", "--mode", mode,
    "--duration", "13.2"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
t0 = time.monotonic()
c0, s0 = cpu_ns(), stat_ticks()
rows, last_c, last_t, (last_th, last_r), last_u = [], c0, t0, per_thread_ns(), compute_us()
for name, a, b in phases:
    while time.monotonic() - t0 < b:
        time.sleep(0.002)
    now, c, (th, r), u = time.monotonic(), cpu_ns(), per_thread_ns(), compute_us()
    pct = lambda ns: round(100.0 * ns / 1e9 / (now - last_t), 2)
    threads = {n: pct(v - last_th.get(n, 0)) for n, v in sorted(th.items())}
    wakeups = {n: round((v - last_r.get(n, 0)) / (now - last_t)) for n, v in sorted(r.items())}
    rows.append({"phase": name, "s": round(now - last_t, 3), "cpu_pct": pct(c - last_c),
        "control_thread_pct": threads.get("skind-control", 0.0), "threads_pct": threads,
        "wakeups_per_s": wakeups, "tick_compute_pct": round(100.0 * (u - last_u) / 1e6 / (now - last_t), 3)})
    last_c, last_t, last_th, last_r, last_u = c, now, th, r, u
total_s = time.monotonic() - t0
s1 = stat_ticks()
out = sim.communicate()[0].decode().strip().splitlines()
status = subprocess.run([f"{bin_}/skinctl", "status", "--json", "--config", f"{work}/arm.toml"], capture_output=True, text=True).stdout
print(json.dumps({"mode": mode, "cells": int(cells), "phases": rows,
    "total_cpu_pct": round(100.0 * (last_c - c0) / 1e9 / total_s, 2),
    "stat_cpu_pct": round(100.0 * (s1 - s0) / os.sysconf("SC_CLK_TCK") / total_s, 2),
    "skin_sim": json.loads(out[-1]) if out else None,
    "status": json.loads(status) if status.strip() else None}))
PY
    stop_daemon
done
