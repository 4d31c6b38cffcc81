"""An external ROS 1 InterfaceNode (rospy, Debian's system python3) driving ds4d's simulated
Panda: streams world-frame gripper goals (/ds4d/goal_pose, PoseStamped, the gripper pointing
down) along a horizontal circle that starts at CX CY CZ, and finger openings
(/ds4d/goal_gripper_width, Float64), plus one NaN goal and one 0.5 m jump.

Usage: ros1_goal_streamer.py RATE_HZ DURATION_S CX CY CZ  (ROS_MASTER_URI, ROS_HOSTNAME from the
environment; prints a JSON summary with the stamp origin t0, so the receiver can recompute every
goal from its stamp: p = c + r (cos(w (t - t0)) - 1, sin(w (t - t0)), 0))
"""

import json
import math
import sys
import time

import rospy
import trajectory
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64

RADIUS_M = 0.05
PERIOD_S = 8.0


def main():
    rate_hz, duration_s = float(sys.argv[1]), float(sys.argv[2])
    c = [float(v) for v in sys.argv[3:6]]
    rospy.init_node("goal_streamer", anonymous=True, disable_signals=True)
    pose_pub = rospy.Publisher("/ds4d/goal_pose", PoseStamped, queue_size=None)
    width_pub = rospy.Publisher("/ds4d/goal_gripper_width", Float64, queue_size=None)
    deadline = time.time() + 20.0
    while pose_pub.get_num_connections() == 0 or width_pub.get_num_connections() == 0:
        if time.time() > deadline:
            print(json.dumps({"error": "no subscriber"}), flush=True)
            return 1
        time.sleep(0.01)
    time.sleep(0.2)
    clock = trajectory.Clock(time, rate_hz)
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.orientation.x, msg.pose.orientation.w = 1.0, 0.0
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
        secs = int(now)
        msg.header.stamp = rospy.Time(secs, int((now - secs) * 1e9))
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
        pose_pub.publish(msg)
        if k % 5 == 0:
            width_pub.publish(Float64(data=0.04 + 0.02 * math.sin(2 * math.pi * u / 2.0)))
            sent["widths"] += 1
    print(json.dumps({"t0": t0, "radius_m": RADIUS_M, "period_s": PERIOD_S, **sent}), flush=True)
    rospy.signal_shutdown("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
