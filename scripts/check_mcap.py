#!/usr/bin/env python3
"""Reads a claimnav MCAP recording back with the `mcap` package from PyPI (and its protobuf
decoder, which decodes every message with the schema the file carries) and checks it against the
run's JSON (`claimnav sim|run --json --record FILE.mcap`):

- every expected channel is there with its schema (Foxglove's well-known ones where they exist);
- the file is indexed (a summary with chunk indexes and statistics);
- every robot has a pose at every recorded step (one `/robots` scene per step), and in process
  the step count follows from the run's length;
- each robot's first and last pose equal the run JSON's start and end (exactly in process; within
  the sim's pose noise off the wire), and its first `done` state comes at its arrival time;
- log times start at 0 (sim time) and never go back on a channel.

Exits 1 on any failure, and when it checked nothing. Usage: check_mcap.py RUN.json FILE.mcap
"""

import json
import math
import sys

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


class JsonDecoderFactory(McapDecoderFactory):
    """The channels with JSON messages (and a JSON schema)."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json" and schema is not None and schema.encoding == "jsonschema":
            return lambda data: json.loads(data)
        return None


def fail(msg):
    print(f"check_mcap: FAIL: {msg}")
    sys.exit(1)


def main():
    if len(sys.argv) != 3:
        fail("usage: check_mcap.py RUN.json FILE.mcap")
    run = json.load(open(sys.argv[1]))
    robots = run["robots"]
    with open(sys.argv[2], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes or summary.statistics is None:
            fail("no summary with chunk indexes and statistics: the file is not indexed")
        meta = {}
        for m in reader.iter_metadata():
            if m.name == "claimnav":
                meta = dict(m.metadata)
        if str(run["seed"]) != meta.get("seed") or run["method"] != meta.get("method"):
            fail(f"metadata {meta} does not name the run's seed {run['seed']} and method {run['method']}")
        wire = meta.get("source") == "wire"
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        expected = {
            "/map": "foxglove.SceneUpdate",
            "/claims": "foxglove.SceneUpdate",
            "/robots": "foxglove.SceneUpdate",
            "/events": "foxglove.Log",
        }
        for i in range(robots):
            expected[f"/robot_{i}/pose"] = "foxglove.PoseInFrame"
            expected[f"/robot_{i}/plan"] = "foxglove.PosesInFrame"
            expected[f"/robot_{i}/cmd_vel"] = "claimnav.CmdVel"
            expected[f"/robot_{i}/state"] = "claimnav.RobotState"
        for topic, schema in expected.items():
            if topics.get(topic) != schema:
                fail(f"channel {topic}: schema {topics.get(topic)!r}, expected {schema!r}")

        poses = {i: [] for i in range(robots)}
        states = {i: [] for i in range(robots)}
        steps = 0
        last_time = {}
        first_time = None
        messages = 0
        events = []
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            messages += 1
            t = message.log_time
            first_time = t if first_time is None else min(first_time, t)
            if t < last_time.get(channel.topic, 0):
                fail(f"{channel.topic}: log time goes back ({t} after {last_time[channel.topic]})")
            last_time[channel.topic] = t
            topic = channel.topic
            if topic == "/robots":
                steps += 1
            elif topic == "/events":
                events.append(decoded.message)
            elif topic.endswith("/pose"):
                p = decoded.pose.position
                poses[int(topic.split("_")[1].split("/")[0])].append((t / 1e9, p.x, p.y))
            elif topic.endswith("/state"):
                s = decoded
                states[int(topic.split("_")[1].split("/")[0])].append((t / 1e9, s["state"]))
        if messages == 0 or steps == 0:
            fail("no messages")
        if first_time != 0:
            fail(f"log times start at {first_time} ns, not at 0 (sim time)")
        if not run.get("makespan_s") and run["robots_done"] == robots:
            fail("a run with every robot done and no makespan")

        # Every robot at every step (off the wire a lost pose leaves a gap: at most 2 %).
        for i in range(robots):
            n = len(poses[i])
            if (n != steps) if not wire else not (0.98 * steps <= n <= steps):
                fail(f"robot {i}: {n} poses for {steps} steps")
            if len(states[i]) != n:
                fail(f"robot {i}: {len(states[i])} states for {n} poses")
        if not wire and run.get("makespan_s") is not None:
            ticks = round(run["makespan_s"] / 0.02)
            want = math.ceil(ticks / round(meta_dt(meta) / 0.02)) + 1
            if steps != want:
                fail(f"{steps} steps recorded; a run of {run['makespan_s']} s has {want} control steps and its end")
        tol = 0.08 if wire else 1e-9
        checked = 0
        for i in range(robots):
            (t0, x0, y0), (_, x1, y1) = poses[i][0], poses[i][-1]
            start, end = run["start_m"][i], run["end_m"][i]
            if start is None or end is None:
                fail(f"robot {i}: the run JSON has no start or end")
            if math.dist((x0, y0), start) > tol:
                fail(f"robot {i}: first pose ({x0:.3f}, {y0:.3f}) is not its start {start}")
            if math.dist((x1, y1), end) > tol:
                fail(f"robot {i}: last pose ({x1:.3f}, {y1:.3f}) is not where it ended {end}")
            arrival = run["arrival_s"][i]
            done = [t for t, s in states[i] if s == "done"]
            if arrival is not None:
                if not done:
                    fail(f"robot {i} arrived at {arrival} s but never has state done")
                if not (arrival - 1e-6 <= done[0] <= arrival + meta_dt(meta) + 0.05):
                    fail(f"robot {i}: first done state at {done[0]} s, arrival at {arrival} s")
            elif done:
                fail(f"robot {i}: state done at {done[0]} s, but it did not arrive")
            checked += 1
        if checked == 0:
            fail("checked no robot")
        if not events:
            fail("no events")
        grants = sum("granted" in e for e in events)
        if run["method"] in ("claim", "exclusive") and grants < robots:
            fail(f"{grants} grant events for {robots} robots")
        print(
            f"check_mcap: ok: {len(topics)} channels, {messages} messages, {steps} steps x "
            f"{robots} robots, {len(events)} events ({'wire' if wire else 'in process'})"
        )


def meta_dt(meta):
    return float(meta.get("dt_control_s", 0.1))


if __name__ == "__main__":
    main()
