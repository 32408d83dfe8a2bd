#!/usr/bin/env bash
# The fault matrix: `claimnav run` (one process per robot over Zenoh) under message faults and
# process faults, over seeds 1..K, on the given scenarios. Prints a Markdown table: success %,
# runs with a collision, double grants and physical overlaps seen by the independent safety
# monitor, runs that did not finish (deadlock or blocked robots), task-time slowdown against
# the fault-free run of the same seed, wall time.
# Usage: scripts/reliability-matrix.sh [K] [SCENARIOS] [ROWS]   (defaults: 10 "s2 s4" all rows)
#        scripts/reliability-matrix.sh 10 "s2 s4" "drop 20"      (only rows whose name matches)
#        scripts/reliability-matrix.sh 1 s1                      (the reduced matrix CI runs)
set -euo pipefail
cd "$(dirname "$0")/.."
K=${1:-10}
SCENARIOS=${2:-"s2 s4"}
ROWS=${3:-}
cargo build --release -q -p claimnav
bin=./target/release/claimnav
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
rows=(
  "none|"
  "drop 5 %|--faults drop=0.05"
  "drop 20 %|--faults drop=0.2"
  "drop 50 %|--faults drop=0.5"
  "duplicate 20 %|--faults dup=0.2"
  "reorder 20 % + delay 10 % by 50 ms|--faults reorder=0.2,delay=0.1:50ms"
  "coordinator restart at 5 s|--kill-coordinator-at 5"
  "coordinator restart at 20 s|--kill-coordinator-at 20"
  "coordinator restart at 40 s|--kill-coordinator-at 40"
  "agent 0 killed at 10 s|--kill-agent 0@10"
  "agent 1 paused 2 s at 10 s|--pause-agent 1@10:2"
)
echo "| scenario | fault | runs | success % | runs with a collision | double grants | physical overlaps | runs not finished | T_1 slowdown (mean makespan / fault-free) | wall s per run |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for s in $SCENARIOS; do
  for row in "${rows[@]}"; do
    name=${row%%|*}
    args=${row#*|}
    # The fault-free run is always made: the slowdown is measured against it.
    if [ -n "$ROWS" ] && [ "$name" != none ] && [[ "$name" != *"$ROWS"* ]]; then continue; fi
    for seed in $(seq 1 "$K"); do
      # shellcheck disable=SC2086
      $bin run --scenario "$s" --seed "$seed" $args --json 2>/dev/null > "$out/$s-$seed.json" || true
      if [ "$name" = none ]; then cp "$out/$s-$seed.json" "$out/$s-$seed.clean.json"; fi
      cat "$out/$s-$seed.json"
    done | python3 scripts/reliability_row.py "$s" "$name" "$out" "$K"
  done
done
