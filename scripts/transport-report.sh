#!/usr/bin/env bash
# Runs `claimnav run` (one process per robot over Zenoh, lockstep) on s1–s4 for seeds 1..K and
# prints a Markdown table of outcome, pose→command latency, CPU per agent and traffic.
# Usage: scripts/transport-report.sh [K]   (K = 5 by default; about a minute)
set -euo pipefail
cd "$(dirname "$0")/.."
K=${1:-5}
cargo build --release -q -p claimnav
echo "| scenario | processes | runs | success % | collisions | pose→command p50 / p99 (ms, median over runs) | agent CPU per run (s, avg) | agent CPU (% of wall) | messages per run | KiB per run | T_mpc median / p99 (ms) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for s in s1 s2 s3 s4; do
  for seed in $(seq 1 "$K"); do
    # A failed run prints its JSON; one that prints none (it crashed, or could not start)
    # stands as {"crashed": SEED}: counted as a failure, never dropped.
    out=$(./target/release/claimnav run --scenario "$s" --seed "$seed" --json) || true
    if [ -n "$out" ]; then printf '%s\n' "$out"; else printf '{"crashed": %s}\n' "$seed"; fi
  done | python3 scripts/transport_row.py "$s"
done
