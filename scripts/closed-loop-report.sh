#!/usr/bin/env bash
# Runs `claimnav sim` for methods claim and never over seeds 1..K on s1–s4 and prints a
# Markdown table. Usage: scripts/closed-loop-report.sh [K]   (K = 10 by default; ~4 minutes)
set -euo pipefail
cd "$(dirname "$0")/.."
K=${1:-10}
cargo build --release -q -p claimnav
echo "| scenario | method | robots | runs | success % | runs with a collision % | runs with an infeasible solve % | left held areas | T_mpc median / p99 / max (ms) | T_1 min / avg / max (s) |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for s in s1 s2 s3 s4; do
  for method in claim never; do
    for seed in $(seq 1 "$K"); do
      ./target/release/claimnav sim --scenario "$s" --method "$method" --seed "$seed" --json || true
    done | python3 scripts/closed_loop_table.py "$s" "$method"
  done
done
