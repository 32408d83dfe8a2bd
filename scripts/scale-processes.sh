#!/usr/bin/env bash
# One process per robot at wall-clock pace, growing fleets on generated warehouses: S4 (12
# robots), 30 and 50 on a 12-aisle warehouse, 100 on gen100. Each fleet runs SECONDS of sim
# time (60 by default: the figures are per control step, a whole 100-robot run lasts 432 s of
# sim time); prints a Markdown row per fleet and writes every run's JSON to OUT.
# $CLAIMNAV_SCALE_ARGS: flags added to every run (`--router`: every process a client of one
# zenohd, the router topology).
# Usage: scripts/scale-processes.sh [SECONDS] [OUT]   (about 5 min at 60 s)
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_SIM=${1:-60}
OUT=${2:-target/scale-processes.jsonl}
bin=${CLAIMNAV_BIN:-./target/release/claimnav}
[ -n "${CLAIMNAV_BIN:-}" ] || cargo build --release -q -p claimnav
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$bin" map generate warehouse --aisles 12 --aisle-length-m 4.8 --stations-per-aisle-end 3 -o "$tmp/w50.toml" >/dev/null
"$bin" map generate warehouse --aisles 20 --aisle-length-m 6.4 --stations-per-aisle-end 3 -o "$tmp/gen100.toml" >/dev/null
: > "$OUT"
for fleet in "12 --scenario s4" "30 --map $tmp/w50.toml" "50 --map $tmp/w50.toml" "100 --map $tmp/gen100.toml"; do
  set -- $fleet
  n=$1; shift
  # A run that prints nothing stands as {"crashed": N}: reported, never dropped.
  out=$("$bin" run "$@" --robots "$n" --seed 1 --realtime --max-time-s "$SECONDS_SIM" ${CLAIMNAV_SCALE_ARGS:-} --json 2>/dev/null) || true
  if [ -n "$out" ]; then printf '%s\n' "$out"; else printf '{"crashed": %s}\n' "$n"; fi
done | tee "$OUT" | python3 scripts/scale_row.py
