"""`ds4d dataset export --format lerobot` against LeRobot itself (lerobot 0.4, offline): the
exported dataset opens with `LeRobotDataset`, every frame equals the HDF5 file's, images
exactly with `--video none` (PNG is lossless) and within a stated tolerance as H.264 video
(decoded by LeRobot's default backend, torchcodec), timestamps pass LeRobot's own checks at its
default tolerance, episodes keep their lengths and boundaries, the statistics load and match
the data, a DataLoader pass runs to the end and LeRobot's trainer takes it; the same after
`--append`."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import ds4d_bin

os.environ.setdefault("HF_HUB_OFFLINE", "1")
lerobot_dataset = pytest.importorskip("lerobot.datasets.lerobot_dataset")

# H.264 (crf 18, yuv420p) against the source pixels, in 8-bit levels: each image's mean absolute
# error, and its 99th percentile (4:2:0 chroma blurs the red cube's edges; measured: mean 1.6-2.0,
# p99 up to 28)
VIDEO_MEAN_ABS_MAX = 3.0
VIDEO_P99_ABS_MAX = 48
CAMERAS = ("agentview", "eye_in_hand")


def export(src: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    args = [str(ds4d_bin()), "dataset", "export", str(src), "--format", "lerobot"]
    args += ["--out", str(out), "--json", *extra]
    return subprocess.run(args, capture_output=True, text=True)


def demos(path: Path) -> list[dict[str, np.ndarray]]:
    """Each demo's arrays, in robomimic's order."""
    with h5py.File(path) as f:
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        out = []
        for name in names:
            g = f["data"][name]
            obs = g["obs"]
            out.append(
                {
                    "actions": g["actions"][()],
                    "states": g["states"][()],
                    "rewards": g["rewards"][()],
                    "dones": g["dones"][()],
                    "state": np.concatenate(
                        [
                            obs["robot0_eef_pos"][()],
                            obs["robot0_eef_quat"][()],
                            obs["robot0_gripper_qpos"][()],
                        ],
                        axis=1,
                    ),
                    "object": obs["object"][()],
                    "agentview": obs["agentview_image"][()],
                    "eye_in_hand": obs["robot0_eye_in_hand_image"][()],
                }
            )
        return out


PNG = ("--video", "none")


@pytest.fixture(scope="module")
def exported(lift_images, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot") / "lift"
    done = export(lift_images, out, *PNG)
    assert done.returncode == 0, done.stderr
    return out, json.loads(done.stdout)


@pytest.fixture(scope="module")
def exported_video(lift_images, tmp_path_factory):
    """The default export: both cameras as H.264."""
    out = tmp_path_factory.mktemp("lerobot_video") / "lift"
    done = export(lift_images, out)
    assert done.returncode == 0, done.stderr
    return out, json.loads(done.stdout)


@pytest.fixture(scope="module")
def second_file(tmp_path_factory) -> Path:
    """Two more scripted Lift demos with images (seeds 50-51)."""
    second = tmp_path_factory.mktemp("lerobot_second") / "second.hdf5"
    args = [str(ds4d_bin()), "record", "--task", "lift", "--episodes", "2", "--seed", "50"]
    subprocess.run([*args, "--images", "--out", str(second)], check=True, capture_output=True)
    return second


def export_and_append(lift_images, second, out, *extra):
    first = export(lift_images, out, *extra)
    assert first.returncode == 0, first.stderr
    done = export(second, out, "--append", "--task-description", "lift it again", *extra)
    assert done.returncode == 0, done.stderr
    return out, [lift_images, second], json.loads(done.stdout)


@pytest.fixture(scope="module")
def appended(lift_images, second_file, tmp_path_factory):
    """The export of lift_images with second_file appended under another task string."""
    out = tmp_path_factory.mktemp("lerobot_append") / "lift"
    return export_and_append(lift_images, second_file, out, *PNG)


@pytest.fixture(scope="module")
def appended_video(lift_images, second_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot_append_video") / "lift"
    return export_and_append(lift_images, second_file, out)


def check_frames(root: Path, sources: list[Path], tasks: list[str], video: bool = False) -> None:
    """Every frame of the LeRobot dataset at root equals the HDF5 files', in order (images
    exactly, or with `video` within the H.264 tolerance)."""
    dataset = lerobot_dataset.LeRobotDataset(repo_id="ds4d/lift", root=root)
    source = [d for path in sources for d in demos(path)]
    per_file = [len(demos(path)) for path in sources]
    task_of = [t for t, n in zip(tasks, per_file, strict=True) for _ in range(n)]
    unique_tasks = list(dict.fromkeys(tasks))
    lengths = [len(d["actions"]) for d in source]
    assert dataset.meta.total_episodes == len(source)
    assert dataset.meta.total_frames == sum(lengths) == len(dataset)
    assert dataset.fps == 20
    info = dataset.meta.info
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "panda"
    for key, feature in info["features"].items():
        assert feature["names"], f"{key} has no names"
    # episode boundaries and lengths
    episodes = dataset.meta.episodes
    assert list(episodes["length"]) == lengths
    assert list(episodes["dataset_from_index"]) == list(np.cumsum([0] + lengths[:-1]))
    assert sorted(dataset.meta.video_keys) == (
        [f"observation.images.{c}" for c in CAMERAS] if video else []
    )
    errors = []
    index = 0
    for e, demo in enumerate(source):
        for k in range(lengths[e]):
            item = dataset[index]
            assert int(item["episode_index"]) == e
            assert int(item["frame_index"]) == k
            assert int(item["index"]) == index
            assert item["task"] == task_of[e]
            assert int(item["task_index"]) == unique_tasks.index(task_of[e])
            np.testing.assert_array_equal(
                item["action"].numpy(), demo["actions"][k].astype(np.float32)
            )
            np.testing.assert_array_equal(
                item["observation.state"].numpy(), demo["state"][k].astype(np.float32)
            )
            np.testing.assert_array_equal(
                item["observation.environment_state"].numpy(),
                demo["object"][k].astype(np.float32),
            )
            assert float(item["next.reward"]) == np.float32(demo["rewards"][k])
            assert bool(item["next.done"]) == bool(demo["dones"][k])
            assert bool(item["next.success"]) == bool(demo["rewards"][k] >= 1.0)
            assert float(item["timestamp"]) == np.float32(k / 20)
            # images: LeRobot gives (C, H, W) floats in [0, 1]; PNG kept every byte, video is
            # decoded at the frame's timestamp (LeRobot checks it within tolerance_s, 1e-4 s)
            for camera in CAMERAS:
                image = item[f"observation.images.{camera}"].numpy()
                assert image.shape == (3, 84, 84)
                restored = np.rint(image * 255).astype(np.uint8).transpose(1, 2, 0)
                if video:
                    diff = np.abs(restored.astype(np.int16) - demo[camera][k])
                    errors.append((diff.mean(), np.percentile(diff, 99)))
                else:
                    np.testing.assert_array_equal(restored, demo[camera][k])
            index += 1
    if video:
        mean_abs, p99 = np.array(errors).T
        print(
            f"H.264 vs source, per image: mean abs {mean_abs.mean():.2f} (max "
            f"{mean_abs.max():.2f}), p99 abs max {p99.max():.0f} (of 255)"
        )
        assert mean_abs.max() <= VIDEO_MEAN_ABS_MAX
        assert p99.max() <= VIDEO_P99_ABS_MAX
    # the exact simulator state: float64 in the data files (LeRobot's own loader hands out
    # float32 tensors)
    import pyarrow.parquet as pq

    tables = [pq.read_table(p) for p in sorted((root / "data").glob("*/*.parquet"))]
    states = np.concatenate(
        [np.stack(t.column("observation.sim_state").to_numpy(zero_copy_only=False)) for t in tables]
    )
    assert states.dtype == np.float64
    np.testing.assert_array_equal(states, np.concatenate([d["states"] for d in source]))
    assert list(dataset.meta.tasks.index) == unique_tasks


LIFT = "Lift the red cube off the table."


def test_lerobot_opens_the_export_and_every_frame_equals_the_hdf5(lift_images, exported):
    root, report = exported
    assert report["episodes"] == len(demos(lift_images))
    check_frames(root, [lift_images], [LIFT])


def test_after_append_every_frame_still_equals_the_hdf5_files(appended):
    root, sources, report = appended
    assert report["episodes"] == 5
    check_frames(root, sources, [LIFT, "lift it again"])
    # the statistics cover both files
    meta = lerobot_dataset.LeRobotDatasetMetadata(repo_id="ds4d/lift", root=root)
    actions = np.concatenate([d["actions"] for p in sources for d in demos(p)])
    actions = actions.astype(np.float32).astype(np.float64)
    assert meta.stats["action"]["count"][0] == len(actions)
    np.testing.assert_allclose(meta.stats["action"]["mean"], actions.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(
        meta.stats["action"]["q10"], np.quantile(actions, 0.1, axis=0), atol=1e-12
    )
    # a file with other features is refused, and the dataset is left as it was
    info = (root / "meta" / "info.json").read_text()
    low_dim = root.parent / "low_dim.hdf5"
    args = [str(ds4d_bin()), "record", "--task", "lift", "--episodes", "1", "--out", str(low_dim)]
    subprocess.run(args, check=True, capture_output=True)
    refused = export(low_dim, root, "--append")
    assert refused.returncode != 0 and "features" in refused.stderr
    assert (root / "meta" / "info.json").read_text() == info


def test_the_statistics_load_and_match_the_data(lift_images, exported):
    root, _ = exported
    meta = lerobot_dataset.LeRobotDatasetMetadata(repo_id="ds4d/lift", root=root)
    source = demos(lift_images)
    stats = meta.stats
    for key in ("observation.state", "action", "observation.images.agentview", "next.done"):
        assert {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"} <= set(
            stats[key]
        )
    state = np.concatenate([d["state"] for d in source]).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(stats["observation.state"]["mean"], state.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(stats["observation.state"]["std"], state.std(axis=0), atol=1e-12)
    np.testing.assert_allclose(
        stats["observation.state"]["q99"], np.quantile(state, 0.99, axis=0), atol=1e-12
    )
    assert stats["observation.state"]["count"][0] == len(state)
    pixels = np.concatenate([d["agentview"] for d in source]).reshape(-1, 3) / 255.0
    image = stats["observation.images.agentview"]
    assert image["mean"].shape == (3, 1, 1)
    np.testing.assert_allclose(image["mean"].ravel(), pixels.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(image["q50"].ravel(), np.quantile(pixels, 0.5, axis=0), atol=1e-12)
    assert 0.0 <= image["min"].min() and image["max"].max() <= 1.0


@pytest.mark.parametrize("fixture", ["exported", "exported_video"])
def test_a_dataloader_pass_runs_over_the_whole_dataset(fixture, request):
    import torch

    root, report = request.getfixturevalue(fixture)
    dataset = lerobot_dataset.LeRobotDataset(repo_id="ds4d/lift", root=root)
    loader = torch.utils.data.DataLoader(dataset, batch_size=64, num_workers=2, shuffle=True)
    frames = 0
    for batch in loader:
        assert batch["observation.images.agentview"].shape[1:] == (3, 84, 84)
        frames += len(batch["index"])
    assert frames == report["frames"]


def test_an_existing_dataset_is_refused_unless_overwrite(lift_images, exported, tmp_path):
    root, _ = exported
    info_before = (root / "meta" / "info.json").read_text()
    refused = export(lift_images, root)
    assert refused.returncode != 0
    assert "already exists" in refused.stderr
    assert (root / "meta" / "info.json").read_text() == info_before
    replaced = export(lift_images, root, "--overwrite", "--task-description", "pick it up")
    assert replaced.returncode == 0, replaced.stderr
    meta = lerobot_dataset.LeRobotDatasetMetadata(repo_id="ds4d/lift", root=root)
    assert list(meta.tasks.index) == ["pick it up"]
    # nothing of the staging folders is left beside it
    assert sorted(p.name for p in root.parent.iterdir()) == ["lift"]


def test_a_failed_export_leaves_no_dataset(lift_images, tmp_path):
    broken = tmp_path / "broken.hdf5"
    broken.write_bytes(Path(lift_images).read_bytes())
    with h5py.File(broken, "a") as f:
        del f["data/demo_2/obs/object"]
    out = tmp_path / "never"
    failed = export(broken, out)
    assert failed.returncode != 0
    assert "demo_2" in failed.stderr and "object" in failed.stderr
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["broken.hdf5"]


def probe(path: Path) -> tuple[dict, list[tuple[float, str]]]:
    """ffprobe's view of an MP4 file: its video stream, and each frame's time and picture type."""
    ffprobe = shutil.which("ffprobe")
    assert ffprobe, "ffprobe (Debian's ffmpeg) is installed by scripts/install-deps.sh"
    args = [ffprobe, "-v", "error", "-select_streams", "v", "-of", "json"]
    stream = subprocess.run(
        [*args, "-show_streams", str(path)], check=True, capture_output=True, text=True
    )
    frames = subprocess.run(
        [*args, "-show_frames", "-show_entries", "frame=pts_time,pict_type", str(path)],
        check=True,
        capture_output=True,
        text=True,
    )
    frame_list = [
        (float(f["pts_time"]), f["pict_type"]) for f in json.loads(frames.stdout)["frames"]
    ]
    return json.loads(stream.stdout)["streams"][0], frame_list


def test_lerobot_decodes_the_h264_export_within_tolerance(lift_images, exported_video):
    root, report = exported_video
    assert report["video_files"] == 2
    check_frames(root, [lift_images], [LIFT], video=True)
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["video_path"] == (
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    lengths = [len(d["actions"]) for d in demos(lift_images)]
    episodes = lerobot_dataset.LeRobotDatasetMetadata(repo_id="ds4d/lift", root=root).episodes
    for camera in CAMERAS:
        key = f"observation.images.{camera}"
        feature = info["features"][key]
        assert feature["dtype"] == "video" and feature["shape"] == [84, 84, 3]
        assert feature["info"]["video.codec"] == "h264"
        assert feature["info"]["video.pix_fmt"] == "yuv420p"
        assert feature["info"]["video.fps"] == 20
        # the frames are in the videos, not in the data files
        import pyarrow.parquet as pq

        data = pq.read_schema(next((root / "data").glob("*/*.parquet")))
        assert key not in data.names
        # one file a camera: the episodes one after another, their spans from frame counts
        path = root / "videos" / key / "chunk-000" / "file-000.mp4"
        stream, frames = probe(path)
        assert stream["codec_name"] == "h264" and stream["pix_fmt"] == "yuv420p"
        assert stream["avg_frame_rate"] == stream["r_frame_rate"] == "20/1"
        assert stream["has_b_frames"] == 0
        assert float(stream["start_time"]) == 0.0
        assert len(frames) == sum(lengths)
        assert [t for t, _ in frames] == pytest.approx([k / 20 for k in range(sum(lengths))])
        # a keyframe at least every 2 frames (x264 may add one at a scene cut)
        keyframes = [k for k, (_, p) in enumerate(frames) if p == "I"]
        assert keyframes[0] == 0 and max(np.diff(keyframes + [len(frames)])) <= 2
        assert "B" not in [p for _, p in frames]
        starts = np.cumsum([0] + lengths[:-1])
        assert list(episodes[f"videos/{key}/file_index"]) == [0] * len(lengths)
        assert list(episodes[f"videos/{key}/from_timestamp"]) == [s / 20 for s in starts]
        assert list(episodes[f"videos/{key}/to_timestamp"]) == [
            (s + n) / 20 for s, n in zip(starts, lengths, strict=True)
        ]


def test_after_a_video_append_every_frame_still_matches(appended_video):
    root, sources, report = appended_video
    assert report["episodes"] == 5
    # the appended episodes start a new file of each camera, at time 0
    assert report["video_files"] == 4
    check_frames(root, sources, [LIFT, "lift it again"], video=True)
    meta = lerobot_dataset.LeRobotDatasetMetadata(repo_id="ds4d/lift", root=root)
    key = "observation.images.agentview"
    assert list(meta.episodes[f"videos/{key}/file_index"]) == [0, 0, 0, 1, 1]
    assert meta.episodes[f"videos/{key}/from_timestamp"][3] == 0.0
    # the image statistics are exact over both files' source pixels
    pixels = np.concatenate([d["agentview"] for p in sources for d in demos(p)]).reshape(-1, 3)
    np.testing.assert_allclose(
        meta.stats[key]["mean"].ravel(), pixels.mean(axis=0) / 255.0, atol=1e-12
    )
    np.testing.assert_allclose(
        meta.stats[key]["q90"].ravel(), np.quantile(pixels / 255.0, 0.9, axis=0), atol=1e-12
    )
    # a --video none file does not go into a video dataset
    refused = export(sources[1], root, "--append", *PNG)
    assert refused.returncode != 0 and "video setting" in refused.stderr


def test_without_an_encoder_the_export_says_so_and_writes_nothing(lift_images, tmp_path):
    out = tmp_path / "never"
    env = dict(os.environ, DS4D_FFMPEG=str(tmp_path / "no-ffmpeg-here"))
    args = [str(ds4d_bin()), "dataset", "export", str(lift_images), "--out", str(out)]
    failed = subprocess.run(args, capture_output=True, text=True, env=env)
    assert failed.returncode != 0
    assert "ffmpeg" in failed.stderr and "--video none" in failed.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_record_writes_a_lerobot_dataset_directly(lift_images, second_file, tmp_path):
    """`ds4d record --format lerobot`: the same frames as recording to HDF5 and exporting (the
    recording is deterministic), a second run appends, and no recording file is left."""
    out = tmp_path / "lift"
    args = [str(ds4d_bin()), "record", "--task", "lift", "--images", "--format", "lerobot"]
    first = subprocess.run(
        [*args, "--episodes", "3", "--seed", "0", "--video", "none", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert first.returncode == 0, first.stderr
    check_frames(out, [lift_images], [LIFT])
    more = subprocess.run(
        [*args, "--episodes", "2", "--seed", "50", "--video", "none", "--out", str(out), "--json"],
        capture_output=True,
        text=True,
    )
    assert more.returncode == 0, more.stderr
    assert json.loads(more.stdout)["lerobot"]["episodes"] == 5
    check_frames(out, [lift_images, second_file], [LIFT, LIFT])
    assert [p.name for p in tmp_path.iterdir()] == ["lift"]


def test_lerobot_train_runs_on_the_video_export(exported_video, tmp_path):
    """LeRobot's own trainer (`lerobot-train`, a small ACT on the CPU, no pretrained weights:
    nothing is downloaded) takes the exported dataset, decoding its videos, for three steps."""
    root, _ = exported_video
    train = Path(
        os.environ.get("DS4D_LEROBOT_TRAIN", Path(sys.executable).parent / "lerobot-train")
    )
    args = [str(train), "--dataset.repo_id=ds4d/lift", f"--dataset.root={root}"]
    args += ["--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false"]
    args += ["--policy.pretrained_backbone_weights=null", "--policy.dim_model=64"]
    args += ["--policy.n_heads=2", "--policy.dim_feedforward=128", "--policy.n_encoder_layers=1"]
    args += ["--policy.n_decoder_layers=1", "--policy.chunk_size=10", "--policy.n_action_steps=10"]
    args += ["--steps=3", "--batch_size=4", "--log_freq=1", "--save_checkpoint=false"]
    args += ["--eval_freq=0", "--wandb.enable=false", "--num_workers=0"]
    args += [f"--output_dir={tmp_path / 'train'}"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    log = done.stdout + done.stderr
    assert done.returncode == 0, log[-3000:]
    losses = [float(w.split(":")[1]) for w in log.split() if w.startswith("loss:")]
    assert len(losses) == 3 and all(np.isfinite(losses)), log[-3000:]
    assert "End of training" in log
