"""Reads `claimnav run --realtime --json` outputs (files given, each one or more runs) and prints
a Markdown table comparing topologies: per run, mesh or router, success, makespan, late control
steps, pose→command latency, each process kind's CPU (% of one core), the whole fleet's CPU in
cores (agents, coordinator, sim and router summed) and the messages sent. A figure a run could
not measure is "null", never 0; no run at all is an error.
Usage: python3 scripts/topology_row.py RUN.json [RUN.json ...]   (docs/BENCHMARKS.md, "Peer mesh
or Zenoh router")"""

import sys

from scale_row import fmt, read_runs


def main():
    runs = [v for path in sys.argv[1:] for v in read_runs(open(path).read())]
    if not runs:
        sys.exit("topology_row: no run to report")
    print("| topology | seed | success | makespan (s) | late_steps_pct | pose→command p50 / p99 (ms) "
          "| agent CPU (% of a core, avg) | coordinator CPU (%) | sim CPU (%) | router CPU (%) "
          "| all processes (cores) | messages sent |")
    print("|---" * 12 + "|")
    for v in runs:
        t = v["transport"]
        wall = t["wall_time_s"]
        lat = t["pose_to_command_ms"] or {}
        router = t.get("router")
        share = lambda s: None if s is None else 100.0 * s / wall
        parts = [(t["agent_cpu_s"] or {}).get("avg"), t["coordinator_cpu_s"], t["sim_cpu_s"]]
        if router:
            parts.append(router["cpu_s"])
        total = None
        if None not in parts:
            total = (parts[0] * v["robots"] + sum(parts[1:])) / wall
        makespan = v.get("makespan_s")
        print(f"| {'router' if router else 'mesh'} | {v['seed']} | {'yes' if v['success'] else 'no'} "
              f"| {fmt(makespan)} | {fmt(t['late_steps_pct'])} "
              f"| {fmt(lat.get('p50'))} / {fmt(lat.get('p99'))} "
              f"| {fmt(t['agent_cpu_pct_of_wall']['avg'], 2)} | {fmt(share(t['coordinator_cpu_s']))} "
              f"| {fmt(share(t['sim_cpu_s']))} | {fmt(share(router['cpu_s'])) if router else '—'} "
              f"| {fmt(total, 2)} | {t['messages']} |")


if __name__ == "__main__":
    main()
