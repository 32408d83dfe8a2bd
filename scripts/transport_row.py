"""Reads concatenated `claimnav run --json` objects on stdin; prints one Markdown table row."""
import statistics
import sys

from runs import read_runs

runs = read_runs()
if not runs:
    sys.exit(f"transport_row: no run for {sys.argv[1]}")
# A crashed run counts as a failed run; the figures below are over the runs that reported.
docs = [d for d in runs if "crashed" not in d]
crashed = len(runs) - len(docs)
if not docs:
    print(f"| {sys.argv[1]} | — | {len(runs)} | 0 ({crashed} crashed) |" + " — |" * 7)
    sys.exit(0)
t = [d["transport"] for d in docs]
med = lambda xs: statistics.median(xs) if xs else float("nan")
cells = [
    sys.argv[1],
    t[0]["processes"],
    len(runs),
    "%.0f%s" % (100.0 * sum(d["success"] for d in docs) / len(runs),
                f" ({crashed} crashed)" if crashed else ""),
    sum(d["collisions"] for d in docs),
    "%.2f / %.2f" % (med([x["pose_to_command_ms"]["p50"] for x in t if x["pose_to_command_ms"]]),
                     med([x["pose_to_command_ms"]["p99"] for x in t if x["pose_to_command_ms"]])),
    "%.2f" % med([x["agent_cpu_s"]["avg"] for x in t if x["agent_cpu_s"]]),
    "%.1f" % med([x["agent_cpu_pct_of_wall"]["avg"] for x in t if x["agent_cpu_pct_of_wall"]]),
    "%.0f" % med([x["messages"] for x in t]),
    "%.0f" % med([x["bytes"] / 1024 for x in t]),
    "%.2f / %.2f" % (med([d["t_mpc_ms"]["median"] for d in docs if d["t_mpc_ms"]]),
                     med([d["t_mpc_ms"]["p99"] for d in docs if d["t_mpc_ms"]])),
]
print("| " + " | ".join(str(c) for c in cells) + " |")
