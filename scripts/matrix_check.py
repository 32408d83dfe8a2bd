"""Reads the fault matrix (Markdown, scripts/reliability_matrix.py) on stdin and exits 1 unless
every row holds what docs/RELIABILITY.md says CI holds it to:
- safety on every row: no run with a collision, no double grant, no physical overlap, no
  stranded robot, every one of these measured in every run (a null is a failure, not a 0);
- success on every row but those where an agent is killed (its robot never arrives);
- the fault really happened: every kill row had an agent reported gone in every run, every
  "comes back" row had it back in every run, every drop row dropped messages;
- and there is at least one row: a check that checked nothing fails.
"""
import sys

COLUMNS = 13
bad, rows = [], 0
for line in sys.stdin:
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    if len(cells) < COLUMNS or not cells[2].isdigit():
        continue
    rows += 1
    (scenario, fault, runs, succ, coll, dg, ov, stranded, _waiting, gone_back, dropped) = cells[:11]
    why = []
    if runs == "0":
        why.append("no run")
    for label, cell in (("collisions", coll), ("double grants", dg), ("physical overlaps", ov),
                        ("stranded robots", stranded)):
        if cell != "0":
            why.append(f"{label}: {cell}")
    if "killed" not in fault and succ != "100":
        why.append(f"success {succ} %")
    gone, _, back = gone_back.partition(" / ")
    if "killed" in fault and gone != runs:
        why.append(f"an agent was reported gone in {gone} of {runs} runs")
    if "comes back" in fault and back != runs:
        why.append(f"the agent came back in {back} of {runs} runs")
    if "drop" in fault and not (dropped.isdigit() and int(dropped) > 0):
        why.append(f"messages dropped: {dropped}")
    if why:
        bad.append(f"{scenario} / {fault}: " + "; ".join(why))
for b in bad:
    print("matrix_check: failing row:", b)
if rows == 0:
    print("matrix_check: no row in the matrix: nothing was checked")
    sys.exit(1)
print(f"matrix_check: {rows} rows checked, {len(bad)} failing")
sys.exit(1 if bad else 0)
