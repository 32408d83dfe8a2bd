#!/usr/bin/env python3
"""claimnav's ROS 2 messages against ROS 2's own (rclpy and the message packages from PyPI).

Usage: check_ros_cdr.py ROS_BYTES_COMMAND...   (e.g. target/release/examples/ros_bytes)

Run with LD_LIBRARY_PATH=<venv>/lib AMENT_PREFIX_PATH=<venv> (the wheels' libraries). Checks,
for Twist, Odometry and PoseWithCovarianceStamped:
- the payload claimnav writes (`ros_bytes encode`) is byte for byte the one
  rclpy.serialization.serialize_message writes for the same message, but for CDR's alignment
  padding: Fast-CDR (under rclpy) leaves those bytes as they were in memory (seen: 7f 00 00,
  f0 9d b8 f4), claimnav writes zeros; the padding's place is worked out from the layout here;
- claimnav decodes rclpy's payload to the same fields (`ros_bytes decode`);
- the DDS type name and RIHS01 type hash claimnav puts in its keys are the ones ROS 2 computed,
  as the wheels ship them in share/<package>/msg/<Type>.json.
Exits 1 on any difference, and when it checked nothing.
"""
import json
import os
import subprocess
import sys

from rclpy.serialization import deserialize_message, serialize_message
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
from nav_msgs.msg import Odometry


def covariance(offset):
    return [offset + i + 0.5 for i in range(36)]


def quaternion(q, yaw):
    import math
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def twist(t):
    t.linear.x, t.angular.z = 0.5, -0.25


def header(h, frame):
    h.stamp.sec, h.stamp.nanosec, h.frame_id = 1234, 567_000_000, frame


def pose(p):
    p.pose.position.x, p.pose.position.y = 1.25, -3.5
    quaternion(p.pose.orientation, 0.75)
    p.covariance = covariance(0.0)


def messages():
    t = Twist()
    twist(t)
    o = Odometry()
    header(o.header, "odom")
    o.child_frame_id = "base_link"
    pose(o.pose)
    twist(o.twist.twist)
    o.twist.covariance = covariance(100.0)
    p = PoseWithCovarianceStamped()
    header(p.header, "map")
    pose(p.pose)
    return {"twist": t, "odometry": o, "pose": p}


# Each type's fields in wire order: i4/u4 (4 bytes), f8 (8), s (string: u32 length with its
# NUL, the bytes, the NUL).
HEADER = ["i4", "u4", "s"]
POSE_COV = ["f8"] * 7 + ["f8"] * 36
TWIST = ["f8"] * 6
LAYOUT = {
    "twist": TWIST,
    "odometry": HEADER + ["s"] + POSE_COV + TWIST + ["f8"] * 36,
    "pose": HEADER + POSE_COV,
}


def padding(layout, payload):
    """The payload's padding bytes (offsets), from its layout; alignment counts from the body."""
    pads, at = set(), 4
    for kind in layout:
        size = 8 if kind == "f8" else 4
        while (at - 4) % size:
            pads.add(at)
            at += 1
        if kind == "s":
            n = int.from_bytes(payload[at:at + 4], "little")
            at += 4 + n
        else:
            at += size
    if at != len(payload):
        raise ValueError(f"layout ends at {at}, payload is {len(payload)} bytes")
    return pads


def same_but_padding(name, ours, theirs):
    if len(ours) != len(theirs):
        return False
    pads = padding(LAYOUT[name], theirs)
    return all(a == b or (i in pads and a == 0) for i, (a, b) in enumerate(zip(ours, theirs)))


def close(a, b, path=""):
    """Our decoded JSON against rclpy's message, field by field."""
    if isinstance(a, dict):
        return all(close(v, getattr(b, k), f"{path}.{k}") for k, v in a.items())
    if isinstance(a, list):
        return len(a) == len(b) and all(close(x, y, path) for x, y in zip(a, b))
    if a != b and not (isinstance(a, float) and abs(a - b) < 1e-12):
        print(f"  {path}: claimnav {a!r}, rclpy {b!r}")
        return False
    return True


def main():
    cmd = sys.argv[1:]
    if not cmd:
        print(__doc__)
        return 2
    ours = json.loads(subprocess.run(cmd + ["encode"], check=True, capture_output=True, text=True).stdout)
    prefix = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)[0]
    failed, checked = 0, 0
    for name, msg in messages().items():
        mine = ours[name]
        theirs = serialize_message(msg)
        checked += 1
        if not same_but_padding(name, bytes.fromhex(mine["hex"]), theirs):
            failed += 1
            print(f"{name}: claimnav writes {len(mine['hex']) // 2} bytes, rclpy {len(theirs)}")
            print(f"  claimnav {mine['hex']}\n  rclpy    {theirs.hex()}")
        # Theirs decoded by us.
        out = subprocess.run(cmd + ["decode", name, theirs.hex()], capture_output=True, text=True)
        if out.returncode != 0 or not close(json.loads(out.stdout), msg):
            failed += 1
            print(f"{name}: claimnav does not read rclpy's payload back: {out.stderr.strip()}")
        # Ours decoded by them.
        back = deserialize_message(bytes.fromhex(mine["hex"]), type(msg))
        if not same_but_padding(name, serialize_message(back), theirs):
            failed += 1
            print(f"{name}: rclpy reads claimnav's payload to another message")
        # The type's name and hash, as ROS 2 computed them.
        pkg, kind, ty = mine["type"].split("/")
        with open(os.path.join(prefix, "share", pkg, kind, f"{ty}.json")) as f:
            desc = json.load(f)
        hashes = {h["type_name"]: h["hash_string"] for h in desc["type_hashes"]}
        if hashes.get(mine["type"]) != mine["hash"]:
            failed += 1
            print(f"{name}: claimnav's hash {mine['hash']}, ROS 2's {hashes.get(mine['type'])}")
        if mine["dds_name"] != f"{pkg}::{kind}::dds_::{ty}_":
            failed += 1
            print(f"{name}: DDS name {mine['dds_name']}")
        print(f"{mine['type']}: {len(theirs)} bytes, {len(padding(LAYOUT[name], theirs))} of them padding, {mine['hash'][:18]}…")
    # A payload cut short or with another encapsulation is refused, not misread.
    for bad in [serialize_message(messages()["odometry"])[:100], b"\x00\x00\x00\x00" + bytes(48)]:
        checked += 1
        kind = "odometry" if len(bad) == 100 else "twist"
        out = subprocess.run(cmd + ["decode", kind, bad.hex()], capture_output=True, text=True)
        if out.returncode == 0:
            failed += 1
            print(f"a broken {kind} payload was read: {out.stdout.strip()}")
    if checked == 0:
        print("nothing checked")
        return 1
    print(f"{checked} checks, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
