#!/usr/bin/env python3
"""The task API as an outside system sees it: a plain Zenoh client from PyPI (eclipse-zenoh),
written from docs/task-api.md, against a `claimnav run` it starts itself.

    task_api_client.py path/to/claimnav

Starts a lifelong S2 fleet of three robots fed by nothing but the API, then: a station that is
not on the map and a misspelt field are rejected with their reasons; a task to A33 is
accepted, followed on its status key from `queued` through `active` to `done`, and listed as
done; the run's own figures count exactly these submissions. Exits non-zero on any failure,
and when it checked nothing.
"""

import importlib.metadata
import json
import socket
import subprocess
import sys
import time

import zenoh


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ask(session, key, payload=None, wait_s=30.0):
    """The first reply's JSON to a query on `key`, retried until a coordinator answers."""
    deadline = time.monotonic() + wait_s
    while True:
        kwargs = {"timeout": 1.0}
        if payload is not None:
            kwargs["payload"] = json.dumps(payload)
        for reply in session.get(key, **kwargs):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_string())
            raise SystemExit(f"{key}: an error reply: {reply.err.payload.to_string()}")
        if time.monotonic() > deadline:
            raise SystemExit(f"{key}: no coordinator answered within {wait_s} s")
        time.sleep(0.3)


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    claimnav = sys.argv[1]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    fleet = f"py{free_port()}"
    run = subprocess.Popen(
        [claimnav, "run", "--scenario", "s2", "--robots", "3",
         "--tasks", "scenarios/tasks/s2-api.toml", "--duration-s", "70", "--realtime",
         "--coordinator-listen", endpoint, "--fleet-name", fleet, "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    checks = 0
    try:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        # The coordinator may not listen yet: keep trying to connect for a while.
        conf.insert_json5("connect/timeout_ms", "-1")
        with zenoh.open(conf) as session:
            prefix = f"claimnav/{fleet}/task"
            bad = ask(session, f"{prefix}/submit", {"stations": ["NOWHERE"]})
            assert bad["result"] == "rejected" and bad["reason"] == "unknown_station", bad
            checks += 1
            typo = ask(session, f"{prefix}/submit", {"stations": ["A33"], "dwel_s": 1})
            assert typo["result"] == "rejected" and typo["reason"] == "bad_request", typo
            assert "dwel_s" in typo["message"], typo
            checks += 1
            # Subscribed before submitting, so that the first change is heard.
            statuses = session.declare_subscriber(f"{prefix}/status/*")
            accepted = ask(session, f"{prefix}/submit", {"stations": ["A33"], "dwell_s": 1.0})
            assert accepted["result"] == "accepted", accepted
            task_id = accepted["task_id"]
            checks += 1
            seen = []
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                sample = statuses.try_recv()
                if sample is None:
                    time.sleep(0.05)
                    continue
                st = json.loads(sample.payload.to_string())
                if st["task_id"] != task_id:
                    continue
                seen.append(st)
                if st["state"] in ("done", "failed"):
                    break
            states = [s["state"] for s in seen]
            assert states and states[0] == "queued", states
            assert "active" in states, states
            assert states[-1] == "done", states
            times = [s["t_s"] for s in seen]
            assert times == sorted(times), times
            assert seen[-1]["robot"] is not None and seen[-1]["latency_s"] > 0, seen[-1]
            checks += 1
            listed = ask(session, f"{prefix}/list")
            mine = [t for t in listed if t["task_id"] == task_id]
            assert len(mine) == 1 and mine[0]["state"] == "done", listed
            assert mine[0]["stations"] == ["A33"] and mine[0]["robot"] == seen[-1]["robot"], mine
            checks += 1
        out, _ = run.communicate(timeout=180)
        result = json.loads(out)
        assert result["api_submitted"] == 1 and result["api_rejected"] == 2, result
        assert result["tasks_done"] == 1, result
        assert result["double_grants"] == 0 and result["collisions"] == 0, result
        assert result["success"] is True, result
        checks += 1
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    if checks == 0:
        raise SystemExit("checked nothing")
    version = importlib.metadata.version("eclipse-zenoh")
    print(f"task API from Python (eclipse-zenoh {version}): "
          f"{checks} checks passed; task {task_id} {' → '.join(states)}, by robot {seen[-1]['robot']} "
          f"in {seen[-1]['latency_s']:.1f} s")


if __name__ == "__main__":
    main()
