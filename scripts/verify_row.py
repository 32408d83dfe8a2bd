"""Reads one `claimnav verify --json` object on stdin, prints a Markdown table row."""
import json
import sys

label, args = sys.argv[1], sys.argv[2]
d = json.load(sys.stdin)
policy = d["policy"]
if "--sharing off" in args:
    policy += ", sharing off"
if "--claim-ahead far" in args:
    policy += ", claim-ahead far"
cells = [label, policy, d["robots"], f'{d["instances"]:,}', f'{d["rejected"]:,}', f'{d["states_explored"]:,}',
         f'{d["shared_states"]:,}', d["safety_violations"], d["deadlocks"], f'{d["elapsed_s"]:.1f}',
         f"`claimnav verify {args}`"]
print("| " + " | ".join(str(c) for c in cells) + " |")
