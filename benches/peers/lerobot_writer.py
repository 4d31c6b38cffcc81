"""LeRobot's own writer (``LeRobotDataset.create`` + ``add_frame`` + ``save_episode`` +
``finalize``, lerobot 0.4) fed the frames of a ds4d robomimic file: the peer of
``ds4d bench export``. The features are the ones ``ds4d dataset export --format lerobot``
writes (cameras as H.264 video, LeRobot's ``vcodec="h264"``, or as PNG image features), every
frame is read from the HDF5 file into memory before the clock starts, and the writer gets
LeRobot's recording default of 4 image-writer threads per camera.

Usage: lerobot_writer.py FILE.hdf5 OUT_DIR FPS TASK VIDEO  (VIDEO: h264 or none; prints one JSON
line: frames, episodes, write_s, lerobot's version)
"""

import json
import sys
import time

import h5py
import lerobot
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

CAMERAS = (("agentview_image", "agentview"), ("robot0_eye_in_hand_image", "eye_in_hand"))


def load(path):
    with h5py.File(path) as f:
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        demos = []
        for name in names:
            g = f["data"][name]
            obs = g["obs"]
            demo = {
                "observation.state": np.concatenate(
                    [
                        obs["robot0_eef_pos"][()],
                        obs["robot0_eef_quat"][()],
                        obs["robot0_gripper_qpos"][()],
                    ],
                    axis=1,
                ).astype(np.float32),
                "observation.environment_state": obs["object"][()].astype(np.float32),
                "observation.sim_state": g["states"][()],
                "action": g["actions"][()].astype(np.float32),
                "next.reward": g["rewards"][()].astype(np.float32)[:, None],
                "next.done": g["dones"][()].astype(bool)[:, None],
                "next.success": (g["rewards"][()] >= 1.0)[:, None],
            }
            for key, camera in CAMERAS:
                if key in obs:
                    demo[f"observation.images.{camera}"] = obs[key][()]
            demos.append(demo)
    return demos


def features_of(demo, video):
    features = {}
    for key, values in demo.items():
        if key.startswith("observation.images."):
            features[key] = {
                "dtype": "video" if video else "image",
                "shape": values.shape[1:],
                "names": ["height", "width", "channels"],
            }
        else:
            features[key] = {
                "dtype": str(values.dtype),
                "shape": values.shape[1:],
                "names": [f"{key}_{i}" for i in range(values.shape[1])],
            }
    return features


def main():
    path, out, fps, task = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    video = sys.argv[5] == "h264"
    demos = load(path)
    cameras = sum(1 for key in demos[0] if key.startswith("observation.images."))
    started = time.perf_counter()
    dataset = LeRobotDataset.create(
        repo_id="ds4d/bench",
        fps=fps,
        root=out,
        robot_type="panda",
        features=features_of(demos[0], video),
        use_videos=video,
        image_writer_threads=4 * cameras,
        vcodec="h264",
    )
    frames = 0
    for demo in demos:
        for k in range(len(demo["action"])):
            frame = {key: values[k] for key, values in demo.items()}
            frame["task"] = task
            dataset.add_frame(frame)
            frames += 1
        dataset.save_episode()
    dataset.finalize()
    write_s = time.perf_counter() - started
    print(
        json.dumps(
            {
                "frames": frames,
                "episodes": len(demos),
                "write_s": write_s,
                "lerobot": lerobot.__version__,
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
