#!/usr/bin/env bash
# The fault matrix: `claimnav run` (one process per robot over Zenoh) under message faults and
# process faults, over seeds 1..K, on the given scenarios, in lockstep and at wall-clock pace.
# Prints a Markdown table: success %, runs with a collision, double grants and physical
# overlaps seen by the independent safety monitor, stranded robots (not home although alive and
# needing nothing a dead agent's robot holds: a deadlock), robots waiting on a dead agent's
# robot, task-time slowdown against the fault-free run of the same seed and pace, wall time.
# Usage: scripts/reliability-matrix.sh [K] [SCENARIOS] [ROWS]   (defaults: 10 "s2 s4" all rows)
#        scripts/reliability-matrix.sh 10 "s2 s4" "drop 20 %"    (only rows whose name has it)
#        scripts/reliability-matrix.sh 1 s1                      (the reduced matrix CI runs)
# The rows are listed in scripts/reliability_matrix.py.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${CLAIMNAV_BIN:-}" ]; then
  cargo build --release -q -p claimnav
fi
exec python3 scripts/reliability_matrix.py "${1:-10}" "${2:-s2 s4}" "${3:-}"
