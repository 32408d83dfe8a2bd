"""Reads `claimnav run --realtime --json` lines (scripts/scale-processes.sh) and prints a Markdown
table: per fleet size, late control steps, pose→command latency, each agent's CPU and peak RSS,
the coordinator's and the sim's CPU (and the Zenoh router's, when the runs had one), and the
safety figures. A run that crashed is a row that says so; no input at all is an error."""

import json
import sys


def fmt(x, nd=1):
    return "null" if x is None else f"{x:.{nd}f}"


def read_runs(text):
    """The runs in `text`: one JSON value per run, pretty-printed or not, one after the other."""
    rows, at = [], 0
    decoder = json.JSONDecoder()
    while text[at:].strip():
        at += len(text[at:]) - len(text[at:].lstrip())
        v, at = decoder.raw_decode(text, at)
        rows.append(v)
    return rows


def main():
    rows = read_runs(sys.stdin.read())
    if not rows:
        sys.exit("scale_row: no run to report")
    routed = any((v.get("transport") or {}).get("router") for v in rows)
    router_head = " router CPU (% of one core) / peak RSS (MB) |" if routed else ""
    print("| robots | processes | late_steps_pct | pose→command p50 / p99 (ms) | agent CPU (% of one core, avg / max) | agent peak RSS (MB, avg / max) | coordinator CPU (% of one core) | sim CPU (% of one core) |" + router_head + " T_mpc median / p99 (ms) | double grants / collisions / overlaps | robots home in the window |")
    print("|---" * (11 + routed) + "|")
    for v in rows:
        if "crashed" in v:
            print(f"| {v['crashed']} | crashed: no JSON |" + " |" * (9 + routed))
            continue
        t = v["transport"]
        wall = t["wall_time_s"]
        lat = t["pose_to_command_ms"] or {}
        cpu, rss, mpc = t["agent_cpu_pct_of_wall"], t["agent_rss_max_mb"], v["t_mpc_ms"]
        share = lambda s: None if s is None else 100.0 * s / wall
        router = t.get("router")
        router_cell = ""
        if routed:
            router_cell = (f" {fmt(share(router['cpu_s']))} / {fmt(router['rss_max_mb'])} |"
                           if router else " no router |")
        print(
            f"| {v['robots']} | {t['processes']} | {fmt(t['late_steps_pct'])} "
            f"| {fmt(lat.get('p50'))} / {fmt(lat.get('p99'))} "
            f"| {fmt(cpu['avg'], 2)} / {fmt(cpu['max'], 2)} | {fmt(rss['avg'])} / {fmt(rss['max'])} "
            f"| {fmt(share(t['coordinator_cpu_s']))} | {fmt(share(t['sim_cpu_s']))} |{router_cell}"
            f" {fmt(mpc['median'], 2)} / {fmt(mpc['p99'], 1)} "
            f"| {v['double_grants']} / {v['collisions']} / {v['physical_overlaps']} "
            f"| {v['robots_done']} of {v['robots']} in {fmt(t['sim_time_s'], 0)} s |"
        )

if __name__ == "__main__":
    main()
