"""Reads concatenated `claimnav sim --json` objects on stdin, prints one Markdown table row."""
import json
import sys

docs = []
decoder = json.JSONDecoder()
text = sys.stdin.read()
i = 0
while i < len(text):
    while i < len(text) and text[i].isspace():
        i += 1
    if i >= len(text):
        break
    obj, i = decoder.raw_decode(text, i)
    docs.append(obj)
n = len(docs)


def pct(f):
    return 100.0 * sum(1 for d in docs if f(d)) / n


med = sorted(d["t_mpc_ms"]["median"] for d in docs)[n // 2]
p99 = max(d["t_mpc_ms"]["p99"] for d in docs)
mx = max(d["t_mpc_ms"]["max"] for d in docs)
t = [d["t_task_s"] for d in docs if d["t_task_s"] is not None]
tt = f"{min(t):.1f} / {sum(t) / len(t):.1f} / {max(t):.1f}" if t else "-"
left = sum(d["left_held_areas"] for d in docs)
cells = [sys.argv[1], sys.argv[2], docs[0]["robots"], n, f"{pct(lambda d: d['success']):.0f}", f"{pct(lambda d: d['collisions'] > 0):.0f}",
         f"{pct(lambda d: d['infeasible_solves'] > 0):.0f}", left, f"{med:.2f} / {p99:.2f} / {mx:.2f}", tt]
print("| " + " | ".join(str(c) for c in cells) + " |")
