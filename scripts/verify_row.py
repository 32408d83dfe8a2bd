"""Reads one `claimnav verify --json` object on stdin, prints a Markdown table row."""
import json
import sys

label, args = sys.argv[1], sys.argv[2]
d = json.load(sys.stdin)
cells = [label, d["policy"], d["robots"], f'{d["instances"]:,}', f'{d["rejected"]:,}', f'{d["states_explored"]:,}',
         d["safety_violations"], d["deadlocks"], f'{d["elapsed_s"]:.1f}', f"`claimnav verify {args}`"]
print("| " + " | ".join(str(c) for c in cells) + " |")
