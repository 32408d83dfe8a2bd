#!/usr/bin/env python3
"""Watches a running fleet live, as the Foxglove app would: starts `claimnav run ... --serve
127.0.0.1:0 --json` (extra arguments are passed on), connects to the live view with the
Foxglove WebSocket protocol (`foxglove.sdk.v1`, the `websockets` package from PyPI), subscribes
to every robot's pose and decodes each with the protobuf schema the server advertised (the
`protobuf` package). Checks that every robot's poses arrive while the run goes, that they move,
and that each robot's last pose is where the run's JSON says it ended.

Exits 1 on any failure, and when it received nothing.
Usage: check_live.py CLAIMNAV_BINARY RUN_ARGS...
"""

import base64
import json
import math
import re
import struct
import subprocess
import sys
import threading
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect


def fail(msg):
    print(f"check_live: FAIL: {msg}")
    sys.exit(1)


def message_class(name, schema_b64):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def main():
    if len(sys.argv) < 3:
        fail("usage: check_live.py CLAIMNAV_BINARY RUN_ARGS...")
    cmd = [sys.argv[1], "run", *sys.argv[2:], "--serve", "127.0.0.1:0", "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    port = None
    stderr_lines = []
    deadline = time.time() + 120
    while port is None:
        line = proc.stderr.readline()
        if not line:
            fail(f"the run ended before serving: {''.join(stderr_lines)[-600:]}")
        stderr_lines.append(line)
        m = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
        if m:
            port = int(m.group(1))
        if time.time() > deadline:
            fail("no live view announced")
    threading.Thread(target=lambda: stderr_lines.extend(proc.stderr), daemon=True).start()

    poses = {}
    first_wall = {}
    started = time.time()
    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], proxy=None,
                 max_size=64 << 20, open_timeout=30) as ws:
        channels, subscribed, classes = {}, {}, {}
        next_sub = 1
        while True:
            try:
                m = ws.recv(timeout=30)
            except Exception:
                break
            if isinstance(m, str):
                msg = json.loads(m)
                if msg.get("op") == "advertise":
                    subs = []
                    for c in msg["channels"]:
                        channels[c["id"]] = c
                        hit = re.fullmatch(r"/robot_(\d+)/pose", c["topic"])
                        if hit and c["id"] not in subscribed.values():
                            if c["schemaEncoding"] != "protobuf" or c["schemaName"] != "foxglove.PoseInFrame":
                                fail(f"{c['topic']}: schema {c['schemaName']} ({c['schemaEncoding']})")
                            classes[next_sub] = (int(hit.group(1)), message_class(c["schemaName"], c["schema"]))
                            subscribed[next_sub] = c["id"]
                            subs.append({"id": next_sub, "channelId": c["id"]})
                            next_sub += 1
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                if m[0] != 1:
                    continue
                sub, log_time = struct.unpack_from("<IQ", m, 1)
                if sub not in classes:
                    continue
                robot, cls = classes[sub]
                p = cls.FromString(m[13:])
                poses.setdefault(robot, []).append((log_time / 1e9, p.pose.position.x, p.pose.position.y))
                first_wall.setdefault(robot, time.time() - started)
    out, _ = proc.communicate(timeout=120)
    if proc.returncode != 0:
        fail(f"the run exited {proc.returncode}: {''.join(stderr_lines)[-600:]}")
    run = json.loads(out)
    robots = run["robots"]
    if not poses:
        fail("received no pose")
    for i in range(robots):
        got = poses.get(i, [])
        if len(got) < 10:
            fail(f"robot {i}: {len(got)} poses received")
        times = [t for t, _, _ in got]
        if times != sorted(times):
            fail(f"robot {i}: poses out of time order")
        moved = math.dist(got[0][1:], got[-1][1:])
        if moved < 0.3:
            fail(f"robot {i}: moved {moved:.2f} m in what was received")
        end = run["end_m"][i]
        if end is None or math.dist(got[-1][1:], end) > 0.08:
            fail(f"robot {i}: last pose received {got[-1][1:]}, it ended at {end}")
    total = sum(len(v) for v in poses.values())
    span = max(t for v in poses.values() for t, _, _ in v)
    print(f"check_live: ok: {total} poses of {robots} robots received live over "
          f"{span:.1f} s of sim time; the first after {min(first_wall.values()):.1f} s of wall time")


if __name__ == "__main__":
    main()
