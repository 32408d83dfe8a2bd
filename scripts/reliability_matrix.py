"""The fault matrix: `claimnav run` (one process per robot over Zenoh) under message faults and
process faults, over seeds 1..K, on the given scenarios. Prints a Markdown table.

Usage: python3 scripts/reliability_matrix.py K "SCENARIOS" [ROWS]
  ROWS: only the row of this name, or else the rows whose name contains it ("wall-clock" selects the rows at
  wall-clock pace, "lockstep" the others); the fault-free row of the same pace is always run:
  slowdowns are measured against it. Several, separated by "|": the rows any of them selects.
The binary is $CLAIMNAV_BIN, or target/release/claimnav. $CLAIMNAV_MATRIX_ARGS: flags added to
every run (`--router`: the matrix through a Zenoh router).
"""
import json
import os
import shlex
import subprocess
import sys

WALL = ", wall-clock pace"
ROWS = [
    ("none", []),
    ("drop 5 %", ["--faults", "drop=0.05"]),
    ("drop 20 %", ["--faults", "drop=0.2"]),
    ("drop 50 %", ["--faults", "drop=0.5"]),
    ("duplicate 20 %", ["--faults", "dup=0.2"]),
    ("reorder 20 % + delay 10 % by 50 ms", ["--faults", "reorder=0.2,delay=0.1:50ms"]),
    ("coordinator restart at 5 s", ["--kill-coordinator-at", "5"]),
    ("coordinator restart at 20 s", ["--kill-coordinator-at", "20"]),
    ("coordinator restart at 40 s", ["--kill-coordinator-at", "40"]),
    ("agent 0 killed at 10 s", ["--kill-agent", "0@10"]),
    ("agent 1 paused 2 s at 10 s", ["--pause-agent", "1@10:2"]),
    ("agent 0 killed at 10 s, coordinator restart at 20 s",
     ["--kill-agent", "0@10", "--kill-coordinator-at", "20"]),
    # At wall-clock pace a fault costs sim time: the task-time slowdown shows.
    ("none" + WALL, ["--realtime"]),
    ("drop 20 %" + WALL, ["--realtime", "--faults", "drop=0.2"]),
    ("reorder 20 % + delay 10 % by 50 ms" + WALL, ["--realtime", "--faults", "reorder=0.2,delay=0.1:50ms"]),
    ("coordinator restart at 20 s" + WALL, ["--realtime", "--kill-coordinator-at", "20"]),
    ("agent 1 paused 15 s at 10 s (its lease expires; it comes back)" + WALL,
     ["--realtime", "--pause-agent", "1@10:15"]),
    ("agent 0 killed at 10 s" + WALL, ["--realtime", "--kill-agent", "0@10"]),
]
HEADER = ("| scenario | fault | runs | success % | runs with a collision | double grants "
          "| physical overlaps | stranded robots (deadlock) | robots waiting on a dead agent's robot "
          "| runs with an agent gone / back | messages dropped by the injector "
          "| T_1 slowdown (mean makespan / fault-free) | wall s per run |")
COLUMNS = 13


def run(binary, scenario, seed, args):
    extra = shlex.split(os.environ.get("CLAIMNAV_MATRIX_ARGS", ""))
    cmd = [binary, "run", "--scenario", scenario, "--seed", str(seed), *args, *extra, "--json"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    try:
        return json.loads(p.stdout)
    except ValueError:
        sys.stderr.write(f"matrix: {' '.join(cmd)} printed no JSON (exit {p.returncode}):\n{p.stderr[-2000:]}\n")
        return None


def row(scenario, name, docs, clean):
    """One Markdown row. A run that printed no JSON counts against every column, and a
    figure a run could not measure (null) is never read as 0: its cell says so, and
    scripts/matrix_check.py fails on it."""
    n = len(docs)
    if n == 0:
        return f"| {scenario} | {name} | 0 |" + " — |" * (COLUMNS - 3)
    ok = [d for d in docs if d is not None]
    failed = n - len(ok)

    def total(key, get=lambda d, k: d.get(k)):
        vals = [get(d, key) for d in ok]
        missing = sum(v is None for v in vals) + failed
        s = sum(v for v in vals if v is not None)
        return f"{s}" if missing == 0 else f"{s} + {missing} runs unmeasured"

    succ = 100.0 * sum(d["success"] for d in ok) / n
    coll = sum(d["collisions"] > 0 for d in ok) + failed
    stranded = sum(d["stranded"] for d in ok) + failed
    waiting = sum(
        sum(1 for u in d["unfinished"] if not u["agent_gone"] and u["blocked_by_gone_agent"] != "no")
        for d in ok)
    gone = sum(bool(d["transport"]["dead_agents"]) or bool(d["transport"]["revived_agents"]) for d in ok)
    back = sum(bool(d["transport"]["revived_agents"]) for d in ok)
    dropped = total("faults_dropped", lambda d, k: d["transport"].get(k))
    ratios = [d["makespan_s"] / clean[d["seed"]] for d in ok
              if d.get("makespan_s") and clean.get(d["seed"])]
    slow = f"{sum(ratios) / len(ratios):.3f}" if ratios else "—"
    wall = sum(d["transport"]["wall_time_s"] for d in ok) / max(len(ok), 1)
    fail_cell = f" ({failed} runs failed to report)" if failed else ""
    # A restart the run ended before is no restart: the row says in how many runs it was not.
    if "coordinator restart" in name:
        missed = sum(not d["transport"].get("coordinator_restarts") for d in ok)
        if missed:
            name += f" (not reached in {missed} of {n} runs: the run ended first)"
    # Runs through a Zenoh router say so (every one of the row's runs must have had one).
    if ok and all(d["transport"].get("router") for d in ok) and not failed:
        name += " (through zenohd)"
    return (f"| {scenario} | {name} | {n} | {succ:.0f}{fail_cell} | {coll} | {total('double_grants')} "
            f"| {total('physical_overlaps')} | {stranded} | {waiting} | {gone} / {back} | {dropped} "
            f"| {slow} | {wall:.1f} |")


def selects(only, name):
    """Whether the filter `only` selects the row `name`: "lockstep" the rows not at wall-clock
    pace, a row's whole name that row alone, anything else the rows whose name contains it."""
    if only == "lockstep":
        return WALL not in name
    if any(n == only for n, _ in ROWS):
        return name == only
    return only in name


def main():
    k = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    scenarios = (sys.argv[2] if len(sys.argv) > 2 else "s2 s4").split()
    only = sys.argv[3] if len(sys.argv) > 3 else ""
    binary = os.environ.get("CLAIMNAV_BIN", "target/release/claimnav")
    selected = [r for r in ROWS if any(selects(part, r[0]) for part in only.split("|"))]
    paces = {WALL in name for name, _ in selected}
    rows = [r for r in ROWS if r in selected or (r[0] in ("none", "none" + WALL) and (WALL in r[0]) in paces)]
    print(HEADER)
    print("|---" * COLUMNS + "|")
    for s in scenarios:
        clean = {False: {}, True: {}}
        for name, args in rows:
            docs = [run(binary, s, seed, args) for seed in range(1, k + 1)]
            if name.startswith("none"):
                clean[WALL in name] = {d["seed"]: d.get("makespan_s") for d in docs if d}
            print(row(s, name, docs, clean[WALL in name]), flush=True)


if __name__ == "__main__":
    main()
