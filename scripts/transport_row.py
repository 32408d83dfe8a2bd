"""Reads concatenated `claimnav run --json` objects on stdin; prints one Markdown table row."""
import statistics
import sys

from runs import read_runs

docs = read_runs()
t = [d["transport"] for d in docs]
med = lambda xs: statistics.median(xs)
cells = [
    sys.argv[1],
    t[0]["processes"],
    len(docs),
    "%.0f" % (100.0 * sum(d["success"] for d in docs) / len(docs)),
    sum(d["collisions"] for d in docs),
    "%.2f / %.2f" % (med([x["pose_to_command_ms"]["p50"] for x in t]), med([x["pose_to_command_ms"]["p99"] for x in t])),
    "%.2f" % med([x["agent_cpu_s"]["avg"] for x in t]),
    "%.1f" % med([x["agent_cpu_pct_of_wall"]["avg"] for x in t]),
    "%.0f" % med([x["messages"] for x in t]),
    "%.0f" % med([x["bytes"] / 1024 for x in t]),
    "%.2f / %.2f" % (med([d["t_mpc_ms"]["median"] for d in docs]), med([d["t_mpc_ms"]["p99"] for d in docs])),
]
print("| " + " | ".join(str(c) for c in cells) + " |")
