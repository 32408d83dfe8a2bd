#!/usr/bin/env bash
# Runs the verification campaign of docs/VERIFICATION.md and prints its tables as Markdown.
# Usage: scripts/verification-report.sh > /tmp/tables.md   (about four minutes on two cores)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p claimnav
B=./target/release/claimnav

row() { # args: label, then claimnav verify args
  local label=$1; shift
  # exit code 1 means "violations found": that is a result to tabulate, not a failure here.
  { "$B" verify "$@" --json || [ $? -eq 1 ]; } | python3 scripts/verify_row.py "$label" "$*"
}

header() {
  echo "| map | policy | robots | instances | rejected | states explored | of them with an area shared | safety violations | deadlocks | time (s) | command |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|"
}

echo "Revision $("$B" verify --scenario s1 --robots 2 --instances 1 --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["revision"])')."
echo
echo "### Exhaustive: every start/goal combination, every interleaving"
echo
header
for m in t_junction dead_end two_lane single_lane capacity split_junction; do
  for r in 2 3 4; do
    row "$m" --map "tests/maps/$m.toml" --robots "$r" --exhaustive
  done
done
row capacity --map tests/maps/capacity.toml --robots 3 --exhaustive --sharing off
row s1 --scenario s1 --robots 2 --exhaustive
row s1 --scenario s1 --robots 3 --exhaustive
row "s1 (stations)" --scenario s1 --robots 4 --exhaustive --stations-only
echo
echo "### Random: random feasible instances, one random interleaving each"
echo
header
row s1 --scenario s1 --robots 3 --instances 25000 --seed 1
row s2 --scenario s2 --robots 6 --instances 25000 --seed 1
row s3 --scenario s3 --robots 9 --instances 25000 --seed 1
row s4 --scenario s4 --robots 12 --instances 25000 --seed 1
row xl --scenario xl --robots 30 --instances 10000 --seed 1
row xl --scenario xl --robots 40 --instances 2000 --seed 1
echo
echo "### Before issue 11: exclusive holds, contested areas claimed far ahead"
echo
header
for m in two_lane single_lane; do
  row "$m" --map "tests/maps/$m.toml" --robots 3 --exhaustive --sharing off --claim-ahead far
done
row s4 --scenario s4 --robots 12 --instances 25000 --seed 1 --sharing off --claim-ahead far
echo
echo "### Algorithm 1 as printed (our reading), same instances"
echo
header
for m in t_junction dead_end two_lane; do
  row "$m" --map "tests/maps/$m.toml" --robots 3 --exhaustive --policy paper
done
row s1 --scenario s1 --robots 3 --instances 25000 --seed 1 --policy paper
row s2 --scenario s2 --robots 6 --instances 25000 --seed 1 --policy paper
row s3 --scenario s3 --robots 9 --instances 25000 --seed 1 --policy paper
row s4 --scenario s4 --robots 12 --instances 25000 --seed 1 --policy paper
row xl --scenario xl --robots 30 --instances 10000 --seed 1 --policy paper
