"""A Cyclone DDS participant (PyPI cyclonedds, ROS 2 type names) listening to ds4d's
SimulatorNode over ROS 2: counts rt/ds4d/joint_states for DURATION_S seconds from the first one,
keeps the last joint state and gripper pose, the /tf child frames, and the transient-local
rt/ds4d/robot_description and rt/ds4d/task_state; and each camera's images (sensor_msgs/Image)
and camera_info: counted, the last image's bytes written to IMAGE_DIR/<camera>.rgb with the joint
positions and the cube pose published at the same stamp (as ros1_sim_listener.py).

Usage: ros2_sim_listener.py DURATION_S IMAGE_DIR  (prints a JSON summary)
"""

import json
import os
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


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    encoding: str = ""
    is_bigendian: types.uint8 = 0
    step: types.uint32 = 0
    data: types.sequence[types.uint8] = field(default_factory=list)


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: types.uint32 = 0
    y_offset: types.uint32 = 0
    height: types.uint32 = 0
    width: types.uint32 = 0
    do_rectify: bool = False


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    distortion_model: str = ""
    d: types.sequence[types.float64] = field(default_factory=list)
    k: types.array[types.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    r: types.array[types.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    p: types.array[types.float64, 12] = field(default_factory=lambda: [0.0] * 12)
    binning_x: types.uint32 = 0
    binning_y: types.uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


CAMERAS = ("agentview", "robot0_eye_in_hand")
KEEP = 400  # stamps of joint states and cube poses kept, to match an image's


def stamp_key(header):
    return (header.stamp.sec, header.stamp.nanosec)


def main():
    duration_s = float(sys.argv[1])
    image_dir = sys.argv[2]
    dp = DomainParticipant(0)
    data = Qos(
        Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(100)
    )
    latched = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    joints_r = DataReader(dp, Topic(dp, "rt/ds4d/joint_states", JointState), qos=data)
    pose_r = DataReader(dp, Topic(dp, "rt/ds4d/gripper_pose", PoseStamped), qos=data)
    tf_r = DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=data)
    urdf_r = DataReader(dp, Topic(dp, "rt/ds4d/robot_description", String), qos=latched)
    task_r = DataReader(dp, Topic(dp, "rt/ds4d/task_state", String), qos=latched)
    image_r = {
        c: DataReader(dp, Topic(dp, f"rt/ds4d/{c}/image_raw", Image), qos=data) for c in CAMERAS
    }
    info_r = {
        c: DataReader(dp, Topic(dp, f"rt/ds4d/{c}/camera_info", CameraInfo), qos=data)
        for c in CAMERAS
    }
    q_at, cube_at = {}, {}
    images = {c: {"count": 0, "arrivals": []} for c in CAMERAS}
    infos = {}

    def remember(table, key, value):
        table[key] = value
        while len(table) > KEEP:
            table.pop(next(iter(table)))

    seen = {
        "stamps": [],
        "names": None,
        "last_q": None,
        "last_pose": None,
        "frames": set(),
        "cube": None,
        "description": "",
        "task_state": None,
    }

    def take():
        now = time.time()
        for m in joints_r.take(100):
            seen["stamps"].append(now)
            seen["names"], seen["last_q"] = list(m.name), list(m.position)
            remember(q_at, stamp_key(m.header), list(m.position))
        for m in pose_r.take(100):
            p = m.pose.position
            seen["last_pose"] = [p.x, p.y, p.z, m.header.frame_id]
        for m in tf_r.take(100):
            for t in m.transforms:
                seen["frames"].add(t.child_frame_id)
                if t.child_frame_id == "cube":
                    v, r = t.transform.translation, t.transform.rotation
                    seen["cube"] = [v.x, v.y, v.z, t.header.frame_id]
                    remember(cube_at, stamp_key(t.header), [v.x, v.y, v.z, r.w, r.x, r.y, r.z])
        for m in urdf_r.take(1):
            seen["description"] = m.data
        for m in task_r.take(10):
            seen["task_state"] = json.loads(m.data)
        for camera in CAMERAS:
            entry = images[camera]
            for m in image_r[camera].take(10):
                entry["count"] += 1
                entry["arrivals"].append(now)
                key = stamp_key(m.header)
                if key in q_at and key in cube_at:
                    with open(os.path.join(image_dir, camera + ".rgb"), "wb") as f:
                        f.write(bytes(m.data))
                    entry.update(
                        {
                            "stamp": list(key),
                            "q": q_at[key],
                            "cube": cube_at[key],
                            "width": m.width,
                            "height": m.height,
                            "encoding": m.encoding,
                            "step": m.step,
                            "is_bigendian": m.is_bigendian,
                            "frame_id": m.header.frame_id,
                            "bytes": len(m.data),
                        }
                    )
            for m in info_r[camera].take(10):
                infos[camera] = {
                    "K": list(m.k),
                    "P": list(m.p),
                    "width": m.width,
                    "height": m.height,
                    "frame_id": m.header.frame_id,
                    "distortion_model": m.distortion_model,
                }

    deadline = time.time() + 30.0
    while not seen["stamps"] and time.time() < deadline:
        take()
        time.sleep(0.002)
    first = seen["stamps"][0] if seen["stamps"] else time.time()
    while time.time() < first + duration_s:
        take()
        time.sleep(0.002)
    in_window = [t for t in seen["stamps"] if t <= first + duration_s]
    for entry in images.values():
        arrivals = entry.pop("arrivals")
        entry["in_window"] = len([t for t in arrivals if first <= t <= first + duration_s])
    print(
        json.dumps(
            {
                "joint_states_in_window": len(in_window),
                "window_s": duration_s,
                "names": seen["names"],
                "last_q": seen["last_q"],
                "last_pose": seen["last_pose"],
                "tf_frames": sorted(seen["frames"]),
                "tf_cube": seen["cube"],
                "description_is_panda": "<robot" in seen["description"]
                and "panda_link7" in seen["description"],
                "task_state": seen["task_state"],
                "images": images,
                "camera_info": infos,
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
