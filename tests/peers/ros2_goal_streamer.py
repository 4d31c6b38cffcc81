"""An external ROS 2 InterfaceNode (Cyclone DDS, ROS 2 type names) driving ds4d's simulated
Panda: the goals of ros1_goal_streamer.py (a horizontal 5 cm circle from CX CY CZ, the gripper
pointing down, one NaN, one 0.5 m jump) on rt/ds4d/goal_pose, finger openings on
rt/ds4d/goal_gripper_width.

Usage: ros2_goal_streamer.py RATE_HZ DURATION_S CX CY CZ  (prints a JSON summary with t0)
"""

import json
import math
import sys
import time
from dataclasses import dataclass

import cyclonedds.idl.types as types
import trajectory
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from ros2_mtm import Header, Point, Pose, PoseStamped, Quaternion, Time

RADIUS_M = 0.05
PERIOD_S = 8.0


@dataclass
class Float64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: types.float64 = 0.0


def main():
    rate_hz, duration_s = float(sys.argv[1]), float(sys.argv[2])
    c = [float(v) for v in sys.argv[3:6]]
    dp = DomainParticipant(0)
    reliable = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(1000),
    )
    pose_w = DataWriter(dp, Topic(dp, "rt/ds4d/goal_pose", PoseStamped), qos=reliable)
    width_w = DataWriter(dp, Topic(dp, "rt/ds4d/goal_gripper_width", Float64), qos=reliable)
    deadline = time.time() + 30.0
    while not pose_w.get_matched_subscriptions() or not width_w.get_matched_subscriptions():
        if time.time() > deadline:
            print(json.dumps({"error": "no subscriber matched"}), flush=True)
            return 1
        time.sleep(0.01)
    time.sleep(0.3)
    clock = trajectory.Clock(time, rate_hz)
    sent = {"goals": 0, "widths": 0, "non_finite": 0, "jump": 0}
    t0 = None
    for k in range(int(rate_hz * duration_s)):
        clock.tick()
        now = time.time()
        t0 = now if t0 is None else t0
        u = now - t0
        a = 2 * math.pi * u / PERIOD_S
        p = [c[0] + RADIUS_M * (math.cos(a) - 1.0), c[1] + RADIUS_M * math.sin(a), c[2]]
        if k == 150:
            p[0] = float("nan")
            sent["non_finite"] += 1
        elif k == 250:
            p[0] += 0.5
            sent["jump"] += 1
        else:
            sent["goals"] += 1
        sec = int(now)
        stamp = Time(sec=sec, nanosec=int((now - sec) * 1e9))
        pose_w.write(
            PoseStamped(
                header=Header(stamp=stamp, frame_id="world"),
                pose=Pose(position=Point(*p), orientation=Quaternion(1.0, 0.0, 0.0, 0.0)),
            )
        )
        if k % 5 == 0:
            width_w.write(Float64(data=0.04 + 0.02 * math.sin(2 * math.pi * u / 2.0)))
            sent["widths"] += 1
    pose_w.wait_for_acks(duration(seconds=2))
    print(json.dumps({"t0": t0, "radius_m": RADIUS_M, "period_s": PERIOD_S, **sent}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
