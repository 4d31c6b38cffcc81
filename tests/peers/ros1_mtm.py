"""A dVRK MTM stand-in for ROS 1 (rospy, Debian's system python3): streams /MTML/measured_cp
(PoseStamped) and /MTML/gripper/measured_js along the scripted trajectory, latches the pedals
(coag pressed = operator present, clutch released), and records whether someone asked for
gravity compensation on /MTML/use_gravity_compensation and what arrived on /MTML/body/servo_cf
and /MTML/move_cp.

Usage: ros1_mtm.py RATE_HZ DURATION_S  (ROS_MASTER_URI, ROS_HOSTNAME from the environment;
prints a JSON summary)
"""

import json
import sys
import time

import rospy
import trajectory
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Bool


def main():
    rate_hz, duration_s = float(sys.argv[1]), float(sys.argv[2])
    rospy.init_node("mtm_stand_in", anonymous=True, disable_signals=True)
    gravity = {"requests": 0, "value": None}

    def on_gravity(msg):
        gravity["requests"] += 1
        gravity["value"] = bool(msg.data)

    rospy.Subscriber("/MTML/use_gravity_compensation", Bool, on_gravity)
    wrench = {"count": 0, "norm": None}

    def on_wrench(msg):
        f = msg.wrench.force
        wrench["count"] += 1
        wrench["norm"] = (f.x * f.x + f.y * f.y + f.z * f.z) ** 0.5

    rospy.Subscriber("/MTML/body/servo_cf", WrenchStamped, on_wrench)
    move = {"count": 0, "last": None}

    def on_move(msg):
        p, q = msg.pose.position, msg.pose.orientation
        move["count"] += 1
        move["last"] = [p.x, p.y, p.z, q.x, q.y, q.z, q.w]

    rospy.Subscriber("/MTML/move_cp", PoseStamped, on_move)
    pose_pub = rospy.Publisher("/MTML/measured_cp", PoseStamped, queue_size=None)
    gripper_pub = rospy.Publisher("/MTML/gripper/measured_js", JointState, queue_size=None)
    coag = rospy.Publisher("/footpedals/coag", Joy, queue_size=1, latch=True)
    clutch = rospy.Publisher("/footpedals/clutch", Joy, queue_size=1, latch=True)
    coag.publish(Joy(buttons=[1]))
    clutch.publish(Joy(buttons=[0]))
    # stream only once the receiver is connected, so every sample can be counted
    deadline = time.time() + 20.0
    while pose_pub.get_num_connections() == 0 or gripper_pub.get_num_connections() == 0:
        if time.time() > deadline:
            print(json.dumps({"error": "no subscriber"}), flush=True)
            return 1
        time.sleep(0.01)
    time.sleep(0.2)
    clock = trajectory.Clock(time, rate_hz)
    sent = 0
    msg = PoseStamped()
    msg.header.frame_id = "MTML_base"
    js = JointState(name=["gripper"], position=[0.0])
    for k in range(int(rate_hz * duration_s)):
        clock.tick()
        now = time.time()
        secs = int(now)
        nsecs = int((now - secs) * 1e9)
        msg.header.stamp = rospy.Time(secs, nsecs)
        u = (secs + nsecs * 1e-9) % 1000.0
        p = trajectory.position_m(u)
        q = trajectory.quaternion_xyzw(u)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
        (
            msg.pose.orientation.x,
            msg.pose.orientation.y,
            msg.pose.orientation.z,
            msg.pose.orientation.w,
        ) = q
        pose_pub.publish(msg)
        sent += 1
        if k % 10 == 0:
            js.header.stamp = msg.header.stamp
            js.position = [trajectory.gripper_rad(u)]
            gripper_pub.publish(js)
    deadline = time.time() + 5.0
    while gravity["requests"] == 0 and time.time() < deadline:
        time.sleep(0.01)
    print(
        json.dumps(
            {
                "poses": sent,
                "gravity_requests": gravity["requests"],
                "gravity_value": gravity["value"],
                "wrenches": wrench["count"],
                "last_force_norm_n": wrench["norm"],
                "moves": move["count"],
                "last_move": move["last"],
            }
        ),
        flush=True,
    )
    rospy.signal_shutdown("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
