#!/usr/bin/env bash
# Regenerates the run shown in docs/demo.md ("A run") from a release demo run: the summary
# the demo (skind-tools' `demo` binary) prints, with the machine and the date, between the page's demo-run markers.
#
#   tools/measure/demo.sh            # builds the demo (release), runs it, rewrites the block
#
# The figure goes to a temporary file; the page keeps no PNG.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
cargo build --release -p skind-tools --bin demo >&2
OUT=$(mktemp -d /tmp/skind-demo.XXXXXX)
trap 'rm -rf "$OUT"' EXIT
target/release/demo --out "$OUT/demo.png" > "$OUT/summary.txt" 2> "$OUT/progress.txt"
MACHINE="$(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), kernel $(uname -r)"
python3 - "$ROOT/docs/demo.md" "$OUT/summary.txt" "$MACHINE" "$(date -u +%Y-%m-%d)" <<'PY'
import sys
page, summary, machine, day = sys.argv[1:]
text = open(page).read()
begin, end = "<!-- demo-run:begin -->\n", "<!-- demo-run:end -->\n"
a, b = text.index(begin) + len(begin), text.index(end)
run = open(summary).read().replace("plot (Fig. 7): " , "plot (Fig. 7): ")
block = (f"`tools/measure/demo.sh` on {day}: `demo` (release build, as root) on {machine}.\n\n"
         "```text\n" + run + "```\n")
open(page, "w").write(text[:a] + block + text[b:])
PY
cat "$OUT/summary.txt"
