"""Reads the fault matrix (Markdown) on stdin; exits 1 if any row shows a collision, a double
grant, a physical overlap or a stranded robot, or if a row without a killed agent did not
succeed every run."""
import sys

bad = []
for line in sys.stdin:
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    if len(cells) < 11 or not cells[2].isdigit():
        continue
    scenario, fault, runs, succ, coll, dg, ov, stranded = cells[:8]
    if coll != "0" or not dg.startswith("0") or ov != "0" or stranded != "0":
        bad.append(line.strip())
    # Safety is required of every row. Success too, except where an agent is killed (its robot
    # never arrives).
    if "killed" not in fault and succ != "100":
        bad.append(line.strip())
for b in bad:
    print("matrix_check: failing row:", b)
sys.exit(1 if bad else 0)
