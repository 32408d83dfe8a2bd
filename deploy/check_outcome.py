"""Reads the sim's JSON outcome (its last output line) on stdin; exits 1 unless every robot
arrived, nobody collided and every agent reported."""
import json
import sys

o = json.loads(sys.stdin.read().strip().splitlines()[-1])
done = sum(a is not None for a in o["arrival_s"])
ok = done == o["robots"] and o["robot_contacts"] == 0 and all(a is not None for a in o["agents"])
print("compose-test: %d/%d robots home at %.1f s, %d collisions, %.1f s wall"
      % (done, o["robots"], o["t_end_s"], o["robot_contacts"], o["wall_time_s"]))
sys.exit(0 if ok else 1)
