#!/usr/bin/env bash
# CI check: `systemd-analyze verify` on systemd/skind@.service (as instance skind@right, with the
# example drop-in) must pass.
#
# verify insists that ExecStart's binary exists. The unit names /usr/local/bin/skind, which a CI
# machine does not have, so the script verifies a temporary copy of the unit whose ExecStart points
# at SKIND_BIN: the freshly built target/{release,debug}/skind if there is one, else a placeholder
# executable written to the temporary directory. Everything else in the unit is verified as shipped.
# Set SKIND_BIN=/path/to/skind to verify against a particular binary.
#
# Installs systemd (apt-get) only when systemd-analyze is missing.
set -euo pipefail

root="$(cd "$(dirname "$0")/../.." && pwd)"
unit="$root/systemd/skind@.service"
dropin_dir="$root/systemd/skind@right.service.d"

if ! command -v systemd-analyze >/dev/null 2>&1; then
    echo "verify-systemd: installing systemd (systemd-analyze missing)"
    export DEBIAN_FRONTEND=noninteractive
    if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
    $sudo apt-get update
    $sudo apt-get install -y systemd
fi

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

bin="${SKIND_BIN:-}"
if [ -z "$bin" ]; then
    for b in "$root/target/release/skind" "$root/target/debug/skind"; do
        if [ -x "$b" ]; then bin="$b"; break; fi
    done
fi
if [ -z "$bin" ]; then
    bin="$tmp/skind"
    printf '#!/bin/sh\nexit 0\n' >"$bin"
    chmod +x "$bin"
fi

# The unit dir holds the template (its name must stay skind@.service) and the drop-in folder.
mkdir -p "$tmp/units"
sed "s|^ExecStart=/usr/local/bin/skind |ExecStart=$bin |" "$unit" >"$tmp/units/skind@.service"
grep -q "^ExecStart=$bin " "$tmp/units/skind@.service" || { echo "verify-systemd: ExecStart not substituted" >&2; exit 1; }
cp -r "$dropin_dir" "$tmp/units/"

# AssertPathExists=/etc/skind/%i.toml is checked at start, not by verify.
out="$(cd "$tmp/units" && SYSTEMD_UNIT_PATH="$tmp/units:" systemd-analyze verify --man=no "$tmp/units/skind@right.service" 2>&1)" || {
    echo "$out" >&2
    echo "verify-systemd: FAILED" >&2
    exit 1
}
# verify exits 0 on some warnings; treat any output about our unit as failure.
if echo "$out" | grep -q "skind@"; then
    echo "$out" >&2
    echo "verify-systemd: warnings about the unit" >&2
    exit 1
fi
echo "verify-systemd: skind@.service OK (ExecStart -> $bin)"
