#!/usr/bin/env python3
"""A ROS 2 base written in Python from rmw_zenoh's documentation, driven by a claimnav agent.

    ros_peer.py path/to/claimnav

Run with LD_LIBRARY_PATH=<venv>/lib AMENT_PREFIX_PATH=<venv> (ROS 2's wheels from PyPI). Nothing
here is claimnav's: the Zenoh session is eclipse-zenoh's, the messages are rclpy's
(serialize_message / deserialize_message), the key format and attachment are rmw_zenoh's as
documented (docs/ros2.md says which). It starts a claimnav coordinator (S1, seed 1, one robot)
and `claimnav agent --ros`, listens as a ROS peer, and checks:
- the agent is in the ROS graph: liveliness tokens of a node `claimnav_agent` in `/robot_0`, a
  publisher on `/robot_0/cmd_vel` (geometry_msgs/msg/Twist) and a subscription on
  `/robot_0/odom` (nav_msgs/msg/Odometry), with ROS 2's own type hashes;
- its commands arrive on the data key built from its publisher's token, decode with rclpy, and
  carry rmw_zenoh's 33-byte attachment (Zenoh's serialisation of sequence number, timestamp,
  16-byte GID: read with zenoh.ext.z_deserialize), sequence numbers counting up by one;
- a unicycle integrating those commands, publishing its pose at 20 Hz, reaches the goal (where
  the in-process run of the same instance ends), also though junk is published on its pose
  topic all along (bad CDR, a NaN, another frame, a pose 50 m off the map);
- when the pose stops for 1.5 s mid-way, the agent sends zero velocity within a second, and
  only zero until poses come back.
Twice: with odometry on `odom` in the map's frame, and with a localiser's
PoseWithCovarianceStamped on `amcl_pose` in a frame rotated and shifted off the map's (the
agent told where it is with --ros-map-frame).
Exits non-zero on any failure, and when it checked nothing.
"""

import json
import math
import os
import socket
import subprocess
import sys
import time

import zenoh
from zenoh.ext import Int64, z_deserialize, z_serialize
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def type_hash(ros_type):
    pkg, kind, name = ros_type.split("/")
    prefix = os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)[0]
    with open(os.path.join(prefix, "share", pkg, kind, f"{name}.json")) as f:
        hashes = {h["type_name"]: h["hash_string"] for h in json.load(f)["type_hashes"]}
    return hashes[ros_type]


def dds_name(ros_type):
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def graph(session, domain):
    """Every ROS 2 liveliness token of the domain, split into its parts."""
    tokens = []
    for reply in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=1.0):
        if reply.ok is not None:
            tokens.append(str(reply.ok.key_expr).split("/"))
    return tokens


def find(tokens, kind, node, ns, topic=None):
    # @ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<ns>/<node>[/<topic>/<type>/<hash>/<qos>]
    for t in tokens:
        if len(t) >= 9 and t[5] == kind and t[7] == ns.replace("/", "%") and t[8] == node:
            if topic is None or (len(t) >= 13 and t[9] == topic.replace("/", "%")):
                return t
    return None


def odometry(x, y, th, v, w, stamp_s, frame="odom"):
    o = Odometry()
    o.header.frame_id = frame
    o.header.stamp.sec = int(stamp_s)
    o.header.stamp.nanosec = int((stamp_s - int(stamp_s)) * 1e9)
    o.child_frame_id = "base_link"
    o.pose.pose.position.x, o.pose.pose.position.y = x, y
    o.pose.pose.orientation.z, o.pose.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
    o.twist.twist.linear.x, o.twist.twist.angular.z = v, w
    return serialize_message(o)


def amcl_pose(x, y, th, stamp_s, frame="map"):
    p = PoseWithCovarianceStamped()
    p.header.frame_id = frame
    p.header.stamp.sec = int(stamp_s)
    p.header.stamp.nanosec = int((stamp_s - int(stamp_s)) * 1e9)
    p.pose.pose.position.x, p.pose.pose.position.y = x, y
    p.pose.pose.orientation.z, p.pose.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
    return serialize_message(p)


# The localiser's map frame of the second drive, in claimnav's map: X, Y, YAW.
FRAME = (1.0, -0.5, 0.3)


def to_frame(x, y, th):
    """A claimnav map pose in FRAME (the inverse of what --ros-map-frame FRAME does)."""
    fx, fy, fyaw = FRAME
    dx, dy = x - fx, y - fy
    c, s = math.cos(-fyaw), math.sin(-fyaw)
    return c * dx - s * dy, s * dx + c * dy, th - fyaw


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    checks = 0
    for pose_topic in ["odom", "amcl_pose"]:
        checks += drive(sys.argv[1], pose_topic)
    if checks == 0:
        raise SystemExit("nothing checked")
    print(f"ros_peer: {checks} checks passed")


def drive(claimnav, pose_topic):
    """One drive to the goal, the pose on `pose_topic`: odom (Odometry in the map's frame) or
    amcl_pose (PoseWithCovarianceStamped in a frame FRAME off the map's, told to the agent);
    the number of checks passed."""
    amcl = pose_topic == "amcl_pose"
    pose_type = "geometry_msgs/msg/PoseWithCovarianceStamped" if amcl else "nav_msgs/msg/Odometry"
    # The instance, and where its robot ends in process: the goal to reach.
    local = json.loads(subprocess.run(
        [claimnav, "sim", "--scenario", "s1", "--seed", "1", "--robots", "1", "--json"],
        check=True, capture_output=True, text=True).stdout)
    (sx, sy), (gx, gy) = local["start_m"][0], local["end_m"][0]
    fleet, domain, ns = f"rospeer{free_port()}", 0, "/robot_0"
    coord, ros = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    logs = open(os.path.join(os.environ.get("TMPDIR", "/tmp"), f"{fleet}.log"), "w")
    procs = [subprocess.Popen(
        [claimnav, "coordinator", "--scenario", "s1", "--seed", "1", "--robots", "1",
         "--listen", coord, "--fleet", fleet], stdout=logs, stderr=logs)]
    checks = 0
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([ros]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    try:
        with zenoh.open(conf) as session:
            extra = ["--pose-topic", "amcl_pose", "--ros-map-frame", ",".join(map(str, FRAME))] if amcl else []
            procs.append(subprocess.Popen(
                [claimnav, "agent", "--id", "0", "--connect", coord, "--fleet", fleet,
                 "--ros", "--ros-connect", ros] + extra, stdout=logs, stderr=logs))
            # The agent in the graph, as `ros2 node list` / `ros2 topic list` would find it.
            deadline = time.monotonic() + 60
            while True:
                tokens = graph(session, domain)
                node = find(tokens, "NN", "claimnav_agent", ns)
                pub = find(tokens, "MP", "claimnav_agent", ns, f"{ns}/cmd_vel")
                sub = find(tokens, "MS", "claimnav_agent", ns, f"{ns}/{pose_topic}")
                if node and pub and sub:
                    break
                if time.monotonic() > deadline:
                    raise SystemExit(f"the agent's node, publisher and subscription not all in the graph: {tokens}")
                time.sleep(0.3)
            assert pub[10] == dds_name("geometry_msgs/msg/Twist"), pub
            assert pub[11] == type_hash("geometry_msgs/msg/Twist"), pub
            assert sub[10] == dds_name(pose_type), sub
            assert sub[11] == type_hash(pose_type), sub
            checks += 1
            # Data keys as rmw_zenoh builds them: <domain>/<topic>/<type>/<hash>.
            cmd_key = f"{domain}/{pub[9].replace('%', '/').strip('/')}/{pub[10]}/{pub[11]}"
            odom_key = f"{domain}/{sub[9].replace('%', '/').strip('/')}/{sub[10]}/{sub[11]}"
            cmds = session.declare_subscriber(cmd_key)
            odom_pub = session.declare_publisher(odom_key)
            gid = bytes(range(16))
            seq = 0

            def publish(payload):
                nonlocal seq
                seq += 1
                odom_pub.put(payload, attachment=z_serialize(
                    (Int64(seq), Int64(time.time_ns()), gid)))

            x, y, th, v, w = sx, sy, 0.0, 0.0, 0.0
            heard_at, last_seq, twists = None, None, 0
            moving_since, pause_at, arrived = None, None, None
            stops_in_pause, moves_in_pause, first_stop_after = 0, 0, None
            t0 = time.monotonic()
            tick, k = 0.02, 0
            while time.monotonic() - t0 < 120:
                now = time.monotonic()
                while (s := cmds.try_recv()) is not None:
                    t = deserialize_message(s.payload.to_bytes(), Twist)
                    a = s.attachment
                    assert a is not None and len(a.to_bytes()) == 33, a
                    n, stamp_ns, g = z_deserialize(tuple[Int64, Int64, bytes], a)
                    assert len(g) == 16 and abs(stamp_ns - time.time_ns()) < 5e9, (n, stamp_ns, g)
                    assert last_seq is None or n == last_seq + 1, (last_seq, n)
                    last_seq, twists = n, twists + 1
                    v, w, heard_at = t.linear.x, t.angular.z, now
                    if abs(v) > 0.01 and moving_since is None:
                        moving_since = now
                    if pause_at is not None and now - pause_at < 1.5:
                        zero = abs(v) < 1e-9 and abs(w) < 1e-9
                        if zero and first_stop_after is None:
                            first_stop_after = now - pause_at
                        if now - pause_at > 1.0:
                            stops_in_pause += zero
                            moves_in_pause += not zero
                # The base's own watchdog: no command for 0.5 s, stop.
                if heard_at is None or now - heard_at > 0.5:
                    v, w = 0.0, 0.0
                x += v * math.cos(th) * tick
                y += v * math.sin(th) * tick
                th += w * tick
                if moving_since is not None and pause_at is None and now - moving_since > 4:
                    pause_at = now
                paused = pause_at is not None and 0 <= now - pause_at < 1.5
                if k % 3 == 0 and not paused:
                    stamp = now - t0
                    if amcl:
                        fx, fy, fth = to_frame(x, y, th)
                        publish(amcl_pose(fx, fy, fth, stamp))
                    else:
                        publish(odometry(x, y, th, v, w, stamp))
                    if k % 21 == 0:
                        # Junk on the same topic, all refused by the agent: bad CDR, a NaN,
                        # another frame, a pose 50 m off the map.
                        publish(b"\x00\x01\x00\x00" + os.urandom(40))
                        if amcl:
                            publish(amcl_pose(float("nan"), fy, fth, stamp))
                            publish(amcl_pose(fx, fy, fth, stamp, frame="odom"))
                            publish(amcl_pose(fx + 50.0, fy, fth, stamp))
                        else:
                            publish(odometry(float("nan"), y, th, v, w, stamp))
                            publish(odometry(x, y, th, v, w, stamp, frame="map"))
                            publish(odometry(x + 50.0, y, th, v, w, stamp))
                if math.hypot(x - gx, y - gy) < 0.15 and abs(v) < 0.05 and pause_at and now - pause_at > 3:
                    arrived = now - t0
                    break
                k += 1
                time.sleep(max(0.0, tick - (time.monotonic() - now)))
            assert twists > 20, f"{twists} commands heard"
            checks += 1
            assert pause_at is not None, "the robot never drove for 4 s"
            assert first_stop_after is not None and first_stop_after < 1.0, \
                f"no zero velocity within 1 s of the odometry stopping ({first_stop_after})"
            assert stops_in_pause > 0 and moves_in_pause == 0, \
                f"while the odometry was off: {stops_in_pause} stops, {moves_in_pause} moving commands"
            checks += 1
            assert arrived is not None, \
                f"not at the goal ({gx:.2f}, {gy:.2f}) in 120 s: at ({x:.2f}, {y:.2f})"
            checks += 1
            print(f"ros_peer ({pose_topic}): the agent found in the graph; {twists} commands (rclpy-decoded, "
                  f"33-byte attachments, sequence 1..{last_seq}); zero velocity {first_stop_after:.2f} s "
                  f"after the poses stopped; at the goal after {arrived:.1f} s, junk on {pose_topic} all along")
    finally:
        for p in procs:
            p.kill()
            p.wait()
        logs.close()
    return checks


if __name__ == "__main__":
    main()
