"""Reads concatenated `claimnav run --json` objects on stdin; prints one row of the fault matrix.
Arguments: scenario, fault name, the directory holding the fault-free runs, K."""
import json
import os
import sys

from runs import read_runs

scenario, fault, clean_dir, k = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
docs = read_runs()
n = len(docs)
if n == 0:
    print(f"| {scenario} | {fault} | 0 | — | — | — | — | — | — | — |")
    sys.exit(0)
succ = 100.0 * sum(d["success"] for d in docs) / n
coll = sum(d["collisions"] > 0 for d in docs)
dg = sum((d.get("double_grants") or 0) for d in docs)
ov = sum((d.get("physical_overlaps") or 0) for d in docs)
missing_monitor = sum(d.get("double_grants") is None for d in docs)
# Runs in which a robot whose agent was alive did not reach its goal.
unfinished = sum(
    d["robots_done"] + len([r for r in d["transport"].get("dead_agents", []) if d["arrival_s"][r] is None])
    < d["robots"]
    for d in docs
)
ratios = []
for d in docs:
    path = os.path.join(clean_dir, f"{scenario}-{d['seed']}.clean.json")
    try:
        c = json.load(open(path))
    except (OSError, ValueError):
        continue
    if d.get("makespan_s") and c.get("makespan_s"):
        ratios.append(d["makespan_s"] / c["makespan_s"])
slow = f"{sum(ratios) / len(ratios):.3f}" if ratios else "—"
wall = sum(d["transport"]["wall_time_s"] for d in docs) / n
dg_cell = f"{dg}" + (f" ({missing_monitor} runs unmonitored)" if missing_monitor else "")
print(f"| {scenario} | {fault} | {n} | {succ:.0f} | {coll} | {dg_cell} | {ov} | {unfinished} | {slow} | {wall:.1f} |")
