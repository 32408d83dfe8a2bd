"""Reads the sim's JSON outcome (its last JSON line) on stdin; exits 1 unless every robot
arrived, nobody collided and every agent reported.
  --gone-and-back ROBOT: also that ROBOT's agent was given up for gone and came back (a cut
                         longer than Zenoh's lease really expired it);
  --never-gone:          also that no agent was ever given up for gone (a cut within the lease).
  --felt:                also that some robot's command missed its control period (a cut that
                         really cut a link at wall-clock pace).
"""
import json
import sys

lines = [l for l in sys.stdin.read().splitlines() if l.startswith("{")]
if not lines:
    sys.exit("compose-test: the sim printed no outcome")
o = json.loads(lines[-1])
done = sum(a is not None for a in o["arrival_s"])
ok = done == o["robots"] and o["robot_contacts"] == 0 and all(a is not None for a in o["agents"])
print("compose-test: %d/%d robots at goal at %.1f s of simulated time, %d collisions, %.1f s wall;"
      " agents gone at the end %s, back %s"
      % (done, o["robots"], o["t_end_s"], o["robot_contacts"], o["wall_time_s"],
         o["dead_agents"], o["revived_agents"]))
args = sys.argv[1:]
if "--felt" in args:
    args.remove("--felt")
    if not o["late_commands"]:
        print("compose-test: no command was late: the cut did not cut the robots off")
        ok = False
if args[:1] == ["--gone-and-back"]:
    robot = int(args[1])
    if robot not in o["revived_agents"] or o["dead_agents"]:
        print(f"compose-test: agent {robot} was not given up for gone and taken back: the cut did not expire its lease")
        ok = False
elif args[:1] == ["--never-gone"]:
    if o["revived_agents"] or o["dead_agents"]:
        print("compose-test: an agent was given up for gone, within its lease")
        ok = False
sys.exit(0 if ok else 1)
