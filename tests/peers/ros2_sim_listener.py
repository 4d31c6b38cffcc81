"""A Cyclone DDS participant (PyPI cyclonedds, ROS 2 type names) listening to ds4d's
SimulatorNode over ROS 2: counts rt/ds4d/joint_states for DURATION_S seconds from the first one,
keeps the last joint state and gripper pose, the /tf child frames, and the transient-local
rt/ds4d/robot_description and rt/ds4d/task_state.

Usage: ros2_sim_listener.py DURATION_S  (prints a JSON summary)
"""

import json
import sys
import time
from dataclasses import dataclass, field

import cyclonedds.idl.types as types
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from ros2_mtm import Header, JointState, PoseStamped, Quaternion, Vector3


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: types.sequence[TransformStamped] = field(default_factory=list)


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


def main():
    duration_s = float(sys.argv[1])
    dp = DomainParticipant(0)
    data = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile,
               Policy.History.KeepLast(100))
    latched = Qos(Policy.Reliability.Reliable(duration(seconds=1)),
                  Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
    joints_r = DataReader(dp, Topic(dp, "rt/ds4d/joint_states", JointState), qos=data)
    pose_r = DataReader(dp, Topic(dp, "rt/ds4d/gripper_pose", PoseStamped), qos=data)
    tf_r = DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=data)
    urdf_r = DataReader(dp, Topic(dp, "rt/ds4d/robot_description", String), qos=latched)
    task_r = DataReader(dp, Topic(dp, "rt/ds4d/task_state", String), qos=latched)
    seen = {"stamps": [], "names": None, "last_q": None, "last_pose": None, "frames": set(),
            "cube": None, "description": "", "task_state": None}

    def take():
        now = time.time()
        for m in joints_r.take(100):
            seen["stamps"].append(now)
            seen["names"], seen["last_q"] = list(m.name), list(m.position)
        for m in pose_r.take(100):
            p = m.pose.position
            seen["last_pose"] = [p.x, p.y, p.z, m.header.frame_id]
        for m in tf_r.take(100):
            for t in m.transforms:
                seen["frames"].add(t.child_frame_id)
                if t.child_frame_id == "cube":
                    v = t.transform.translation
                    seen["cube"] = [v.x, v.y, v.z, t.header.frame_id]
        for m in urdf_r.take(1):
            seen["description"] = m.data
        for m in task_r.take(10):
            seen["task_state"] = json.loads(m.data)

    deadline = time.time() + 30.0
    while not seen["stamps"] and time.time() < deadline:
        take()
        time.sleep(0.002)
    first = seen["stamps"][0] if seen["stamps"] else time.time()
    while time.time() < first + duration_s:
        take()
        time.sleep(0.002)
    in_window = [t for t in seen["stamps"] if t <= first + duration_s]
    print(json.dumps({
        "joint_states_in_window": len(in_window), "window_s": duration_s,
        "names": seen["names"], "last_q": seen["last_q"], "last_pose": seen["last_pose"],
        "tf_frames": sorted(seen["frames"]), "tf_cube": seen["cube"],
        "description_is_panda": "<robot" in seen["description"]
        and "panda_link7" in seen["description"],
        "task_state": seen["task_state"]}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
