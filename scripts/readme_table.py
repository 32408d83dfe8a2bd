"""Reads `claimnav bench --json` (S1–S4, every method) on stdin and prints the README's summary
table: ours beside the paper's (in brackets). Fails on a missing scenario or method."""
import json
import sys

PAPER = {  # success / collision %: claim, joint, never; mean T_1 s: claim, never (paper, Validation)
    "s1": ((100, 0), (92, 0), (90, 10), 12.2, 10.7),
    "s2": ((100, 0), (48, 10), (48, 52), 22.1, 17.4),
    "s3": ((100, 0), (18, 33), (22, 78), 28.0, 18.4),
    "s4": ((100, 0), (4, 48), (8, 92), 41.6, 26.3),
}
v = json.load(sys.stdin)
res = v["results"]
print(f"<!-- from claimnav bench at revision {v['revision']} -->")
print("| scenario | success / collision %: claim | exclusive | joint | never "
      "| mean T_1 s: claim / exclusive / joint / never | delay_pct: claim / exclusive / joint "
      "| T_mpc median / p99 ms: claim | joint |")
print("|---|---|---|---|---|---|---|---|---|")


def sc(r):
    return f"{r['success_pct']:.0f} / {r['collision_pct']:.0f}"


def t_mpc(r):
    t = r["t_mpc_ms"]
    return f"{t['median']:.2f} / {t['p99']:.1f}"


def t1(r):
    return f"{r['t_task_s']['avg']:.1f}" if r["t_task_s"] else "—"


def delay(r):
    return f"{r['delay_pct']:.0f}" if r["delay_pct"] is not None else "—"


for s in ["s1", "s2", "s3", "s4"]:
    c, x, j, n = (res[s][m] for m in ("claim", "exclusive", "joint", "never"))
    p = PAPER[s]
    print(f"| {s} | {sc(c)} ({p[0][0]} / {p[0][1]}) | {sc(x)} | {sc(j)} ({p[1][0]} / {p[1][1]}) "
          f"| {sc(n)} ({p[2][0]} / {p[2][1]}) "
          f"| {t1(c)} / {t1(x)} / {t1(j)} / {t1(n)} ({p[3]} / — / — / {p[4]}) "
          f"| {delay(c)} / {delay(x)} / {delay(j)} | {t_mpc(c)} | {t_mpc(j)} |")
