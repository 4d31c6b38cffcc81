"""A dVRK MTM stand-in for ROS 2 over Cyclone DDS (PyPI `cyclonedds`, no ROS install), with the
ROS 2 type and topic names (`geometry_msgs::msg::dds_::PoseStamped_` on `rt/MTML/measured_cp`):
streams measured_cp (reliable, like a default rclcpp publisher) and gripper/measured_js along
the scripted trajectory, latches the pedals (transient-local), and records whether someone asked
for gravity compensation. Run it only in a private network namespace or on loopback.

Usage: ros2_mtm.py RATE_HZ DURATION_S  (prints a JSON summary)
"""

import json
import sys
import time
from dataclasses import dataclass, field

import cyclonedds.idl.types as types
import trajectory
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: types.int32 = 0
    nanosec: types.uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0
    w: types.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: types.sequence[str] = field(default_factory=list)
    position: types.sequence[types.float64] = field(default_factory=list)
    velocity: types.sequence[types.float64] = field(default_factory=list)
    effort: types.sequence[types.float64] = field(default_factory=list)


@dataclass
class Joy(IdlStruct, typename="sensor_msgs::msg::dds_::Joy_"):
    header: Header = field(default_factory=Header)
    axes: types.sequence[types.float32] = field(default_factory=list)
    buttons: types.sequence[types.int32] = field(default_factory=list)


@dataclass
class Bool(IdlStruct, typename="std_msgs::msg::dds_::Bool_"):
    data: bool = False


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


def main():
    rate_hz, duration_s = float(sys.argv[1]), float(sys.argv[2])
    dp = DomainParticipant(0)
    reliable = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(1000),
    )
    latched = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    pose_w = DataWriter(dp, Topic(dp, "rt/MTML/measured_cp", PoseStamped), qos=reliable)
    grip_w = DataWriter(dp, Topic(dp, "rt/MTML/gripper/measured_js", JointState), qos=reliable)
    coag_w = DataWriter(dp, Topic(dp, "rt/footpedals/coag", Joy), qos=latched)
    clutch_w = DataWriter(dp, Topic(dp, "rt/footpedals/clutch", Joy), qos=latched)
    gravity_r = DataReader(dp, Topic(dp, "rt/MTML/use_gravity_compensation", Bool), qos=latched)
    any_writer = Qos(
        Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(100)
    )
    move_r = DataReader(dp, Topic(dp, "rt/MTML/move_cp", PoseStamped), qos=any_writer)
    wrench_r = DataReader(dp, Topic(dp, "rt/MTML/body/servo_cf", WrenchStamped), qos=any_writer)
    commands = {"moves": 0, "last_move": None, "wrenches": 0, "last_force": None}

    def take_commands():
        for m in move_r.take(100):
            p, q = m.pose.position, m.pose.orientation
            commands["moves"] += 1
            commands["last_move"] = [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
        for w in wrench_r.take(100):
            f = w.wrench.force
            commands["wrenches"] += 1
            commands["last_force"] = [f.x, f.y, f.z]

    coag_w.write(Joy(buttons=[1]))
    clutch_w.write(Joy(buttons=[0]))
    deadline = time.time() + 30.0
    while not pose_w.get_matched_subscriptions() or not grip_w.get_matched_subscriptions():
        if time.time() > deadline:
            print(json.dumps({"error": "no subscriber matched"}), flush=True)
            return 1
        time.sleep(0.01)
    time.sleep(0.3)
    clock = trajectory.Clock(time, rate_hz)
    sent = 0
    for k in range(int(rate_hz * duration_s)):
        clock.tick()
        now = time.time()
        sec = int(now)
        nanosec = int((now - sec) * 1e9)
        u = (sec + nanosec * 1e-9) % 1000.0
        p = trajectory.position_m(u)
        q = trajectory.quaternion_xyzw(u)
        stamp = Time(sec=sec, nanosec=nanosec)
        pose_w.write(
            PoseStamped(
                header=Header(stamp=stamp, frame_id="MTML_base"),
                pose=Pose(position=Point(*p), orientation=Quaternion(*q)),
            )
        )
        sent += 1
        if k % 10 == 0:
            grip_w.write(
                JointState(
                    header=Header(stamp=stamp),
                    name=["gripper"],
                    position=[trajectory.gripper_rad(u)],
                )
            )
            take_commands()
    gravity = []
    deadline = time.time() + 5.0
    while not gravity and time.time() < deadline:
        gravity = [s.data for s in gravity_r.take(10)]
        time.sleep(0.01)
    pose_w.wait_for_acks(duration(seconds=2))
    take_commands()
    print(
        json.dumps(
            {
                "poses": sent,
                "gravity_requests": len(gravity),
                "gravity_value": gravity[-1] if gravity else None,
                **commands,
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
