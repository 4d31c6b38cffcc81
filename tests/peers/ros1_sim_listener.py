"""A ROS 1 node (rospy, Debian's system python3) listening to ds4d's SimulatorNode: counts
/ds4d/joint_states and /ds4d/gripper_pose for DURATION_S seconds from the first joint state and
keeps the last of each, the /tf child frames, the latched /ds4d/robot_description and
/ds4d/task_state; and each camera's images (sensor_msgs/Image) and camera_info: counted, the
last image's bytes written to IMAGE_DIR/<camera>.rgb with the joint positions and the cube pose
published at the same stamp (so the test can draw the same state and compare).

Usage: ros1_sim_listener.py DURATION_S IMAGE_DIR  (ROS_MASTER_URI, ROS_HOSTNAME from the
environment; prints a JSON summary)
"""

import json
import os
import sys
import time

import rospy
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

CAMERAS = ("agentview", "robot0_eye_in_hand")
KEEP = 400  # stamps of joint states and cube poses kept, to match an image's


def stamp_key(header):
    return (header.stamp.secs, header.stamp.nsecs)


def main():
    duration_s = float(sys.argv[1])
    image_dir = sys.argv[2]
    rospy.init_node("sim_listener", anonymous=True, disable_signals=True)
    seen = {
        "joint_states": [],
        "names": None,
        "last_q": None,
        "poses": 0,
        "last_pose": None,
        "tf_frames": set(),
        "tf_messages": 0,
        "tf_cube": None,
        "description": None,
        "task_state": None,
    }

    q_at, cube_at = {}, {}
    images = {c: {"count": 0, "stamps": []} for c in CAMERAS}
    infos = {}

    def remember(table, key, value):
        table[key] = value
        while len(table) > KEEP:
            table.pop(next(iter(table)))

    def on_joints(msg):
        seen["joint_states"].append(time.time())
        seen["names"] = list(msg.name)
        seen["last_q"] = list(msg.position)
        remember(q_at, stamp_key(msg.header), list(msg.position))

    def on_image(camera):
        def callback(msg):
            entry = images[camera]
            entry["count"] += 1
            entry["stamps"].append(time.time())
            key = stamp_key(msg.header)
            if key in q_at and key in cube_at:
                # the newest image whose state is known
                with open(os.path.join(image_dir, camera + ".rgb"), "wb") as f:
                    f.write(msg.data)
                entry.update(
                    {
                        "stamp": list(key),
                        "q": q_at[key],
                        "cube": cube_at[key],
                        "width": msg.width,
                        "height": msg.height,
                        "encoding": msg.encoding,
                        "step": msg.step,
                        "is_bigendian": msg.is_bigendian,
                        "frame_id": msg.header.frame_id,
                        "bytes": len(msg.data),
                    }
                )

        return callback

    def on_info(camera):
        def callback(msg):
            infos[camera] = {
                "K": list(msg.K),
                "P": list(msg.P),
                "width": msg.width,
                "height": msg.height,
                "frame_id": msg.header.frame_id,
                "distortion_model": msg.distortion_model,
            }

        return callback

    def on_pose(msg):
        p, q = msg.pose.position, msg.pose.orientation
        seen["poses"] += 1
        seen["last_pose"] = [p.x, p.y, p.z, q.x, q.y, q.z, q.w, msg.header.frame_id]

    def on_tf(msg):
        seen["tf_messages"] += 1
        for t in msg.transforms:
            seen["tf_frames"].add(t.child_frame_id)
            if t.child_frame_id == "cube":
                v, r = t.transform.translation, t.transform.rotation
                seen["tf_cube"] = [v.x, v.y, v.z, t.header.frame_id]
                remember(cube_at, stamp_key(t.header), [v.x, v.y, v.z, r.w, r.x, r.y, r.z])

    def on_description(msg):
        seen["description"] = msg.data

    def on_task(msg):
        seen["task_state"] = json.loads(msg.data)

    rospy.Subscriber("/ds4d/joint_states", JointState, on_joints)
    rospy.Subscriber("/ds4d/gripper_pose", PoseStamped, on_pose)
    rospy.Subscriber("/tf", TFMessage, on_tf)
    rospy.Subscriber("/ds4d/robot_description", String, on_description)
    rospy.Subscriber("/ds4d/task_state", String, on_task)
    for camera in CAMERAS:
        rospy.Subscriber(
            f"/ds4d/{camera}/image_raw", Image, on_image(camera), queue_size=4, buff_size=1 << 24
        )
        rospy.Subscriber(f"/ds4d/{camera}/camera_info", CameraInfo, on_info(camera))
    deadline = time.time() + 30.0
    while not seen["joint_states"] and time.time() < deadline:
        time.sleep(0.005)
    first = seen["joint_states"][0] if seen["joint_states"] else time.time()
    while time.time() < first + duration_s:
        time.sleep(0.01)
    stamps = [t for t in seen["joint_states"] if t <= first + duration_s]
    description = seen["description"] or ""
    for entry in images.values():
        arrivals = entry.pop("stamps")
        entry["in_window"] = len([t for t in arrivals if first <= t <= first + duration_s])
    print(
        json.dumps(
            {
                "joint_states_in_window": len(stamps),
                "window_s": duration_s,
                "names": seen["names"],
                "last_q": seen["last_q"],
                "poses": seen["poses"],
                "last_pose": seen["last_pose"],
                "tf_messages": seen["tf_messages"],
                "tf_frames": sorted(seen["tf_frames"]),
                "tf_cube": seen["tf_cube"],
                "description_chars": len(description),
                "description_is_panda": "<robot" in description and "panda_link7" in description,
                "task_state": seen["task_state"],
                "images": images,
                "camera_info": infos,
            }
        ),
        flush=True,
    )
    rospy.signal_shutdown("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
