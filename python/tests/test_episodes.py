"""``python -m ds4d.experiments episodes``: the per-episode account of recorded rollouts, on a
file whose every measure is known (two episodes written with h5py in robomimic's
run_trained_agent layout), and its refusals. A real ``eval --dataset_obs`` file is read in
test_robomimic.py."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

from ds4d.experiments.__main__ import main  # noqa: E402
from ds4d.experiments.episodes import EpisodesError, account  # noqa: E402


def hand_quat(yaw_deg: float) -> list[float]:
    """xyzw of a gripper pointing down (180 degrees about x), its x axis at ``yaw_deg``."""
    half = math.radians(yaw_deg) / 2
    return [math.cos(half), math.sin(half), 0.0, 0.0]


def object_quat(yaw_deg: float) -> list[float]:
    half = math.radians(yaw_deg) / 2
    return [0.0, 0.0, math.sin(half), math.cos(half)]


def write_episode(group, hand, hand_yaw, obj, obj_yaw, opening, grip, rewards, seed):
    steps = len(hand)
    obs = group.create_group("obs")
    obs["robot0_eef_pos"] = np.asarray(hand, dtype=np.float64)
    obs["robot0_eef_quat"] = np.asarray([hand_quat(y) for y in hand_yaw])
    obs["robot0_gripper_qpos"] = np.stack([np.asarray(opening) / 2, -np.asarray(opening) / 2], 1)
    obs["object"] = np.asarray(
        [list(p) + object_quat(y) + [0.0, 0.0, 0.0] for p, y in zip(obj, obj_yaw, strict=True)]
    )
    actions = np.zeros((steps, 7))
    actions[:, -1] = grip
    group["actions"] = actions
    group["rewards"] = np.asarray(rewards, dtype=np.float64)
    group["dones"] = np.zeros(steps, dtype=np.int64)
    group.attrs["num_samples"] = steps
    group.attrs["seed"] = seed


@pytest.fixture
def rollouts(tmp_path):
    path = tmp_path / "rollouts.hdf5"
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps(
            {"env_version": "test-1", "env_kwargs": {"reward_scale": 2.0}}
        )
        # a success: closes at step 2, 0.5 cm off in x (0.3 cm over), yaw 100 against 30, lifts 5 cm
        write_episode(
            data.create_group("demo_0"),
            hand=[[0.0, 0.0, 0.9], [0.005, 0.0, 0.85], [0.005, 0.0, 0.823], [0.005, 0.0, 0.87]],
            hand_yaw=[0, 50, 100, 100],
            obj=[[0.0, 0.0, 0.82], [0.0, 0.0, 0.82], [0.0, 0.0, 0.82], [0.0, 0.0, 0.87]],
            obj_yaw=[30, 30, 30, 30],
            opening=[0.08, 0.08, 0.06, 0.041],
            grip=[-1, -1, 1, 1],
            rewards=[0.1, 0.5, 1.9, 2.0],
            seed=7,
        )
        # a failure: never closes; nearest the cube at step 1, 2 cm off in y, by then pushed 3 cm
        write_episode(
            data.create_group("demo_1"),
            hand=[[0.0, 0.0, 0.9], [0.0, 0.05, 0.84], [0.2, 0.2, 1.0]],
            hand_yaw=[0, 0, 0],
            obj=[[0.0, 0.0, 0.82], [0.0, 0.03, 0.82], [0.0, 0.03, 0.821]],
            obj_yaw=[-10, -10, -10],
            opening=[0.08, 0.08, 0.08],
            grip=[-1, -1, -1],
            rewards=[0.1, 0.2, 0.0],
            seed=8,
        )
    return path


def test_every_measure_of_a_known_file(rollouts):
    result = account(rollouts)
    assert result["n"] == 2 and result["successes"] == 1
    assert result["env_versions"] == ["test-1"]
    win, loss = result["episodes"]
    assert (win["demo"], win["seed"], win["steps"], win["success"]) == ("demo_0", 7, 4, True)
    assert win["first_close_step"] == 2 and win["measured_at"] == "first close"
    assert win["measured_step"] == 2
    assert win["hand_object_xy_m"] == pytest.approx(0.005)
    assert win["hand_over_object_m"] == pytest.approx(0.003)
    assert win["yaw_error_deg"] == pytest.approx(-20.0)  # 70 folded by the cube's 90
    assert win["object_start_yaw_deg"] == pytest.approx(30.0)
    assert win["object_moved_before_m"] == pytest.approx(0.0)
    assert win["object_lift_max_m"] == pytest.approx(0.05)
    assert win["opening_min_after_close_m"] == pytest.approx(0.041)
    # reward_scale 2: the 1.9 of step 2 is not a success, only the 2.0
    assert (loss["success"], loss["first_close_step"]) == (False, None)
    assert loss["measured_at"] == "nearest approach" and loss["measured_step"] == 1
    assert loss["hand_object_xy_m"] == pytest.approx(0.02)
    assert loss["hand_over_object_m"] == pytest.approx(0.02)
    assert loss["yaw_error_deg"] == pytest.approx(10.0)
    assert loss["object_moved_before_m"] == pytest.approx(0.03)
    assert loss["object_lift_max_m"] == pytest.approx(0.001)
    assert loss["opening_min_after_close_m"] is None
    assert result["median_successes"]["hand_object_xy_m"] == pytest.approx(0.005)
    assert result["median_failures"]["object_moved_before_m"] == pytest.approx(0.03)
    # the fold follows the object's symmetry; two files pool
    wide = account([rollouts, rollouts], object_symmetry_deg=360.0)
    assert wide["n"] == 4 and wide["successes"] == 2
    assert wide["episodes"][0]["yaw_error_deg"] == pytest.approx(70.0)


def test_the_command_prints_the_failures_and_refuses_what_it_cannot_read(
    rollouts, tmp_path, capsys
):
    text = subprocess.run(
        [sys.executable, "-m", "ds4d.experiments", "episodes", str(rollouts)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert text.returncode == 0, text.stderr
    assert "2 episodes, 1 successes" in text.stdout
    assert "failed rollouts.hdf5 demo_1 (seed 8, 3 steps): never closes" in text.stdout
    assert "demo_0" not in text.stdout.split("\n", 3)[-1]

    def run(*args):
        code = main(["episodes", *map(str, args)])
        out, err = capsys.readouterr()
        return code, out, err

    code, out, _ = run(rollouts, "--json")
    assert code == 0 and json.loads(out)["successes"] == 1

    no_obs = tmp_path / "no-obs.hdf5"
    with h5py.File(rollouts, "r") as src, h5py.File(no_obs, "w") as dst:
        dst.create_group("data")
        src.copy("data/demo_0/actions", dst, "data/demo_0/actions")
    not_hdf5 = tmp_path / "text.hdf5"
    not_hdf5.write_text("not hdf5")
    short = tmp_path / "short.hdf5"
    with h5py.File(rollouts, "r") as src, h5py.File(short, "w") as dst:
        src.copy("data", dst)
        del dst["data/demo_1/obs/object"]
        dst["data/demo_1/obs/object"] = np.zeros((3, 3))
    no_actions = tmp_path / "no-actions.hdf5"
    with h5py.File(rollouts, "r") as src, h5py.File(no_actions, "w") as dst:
        src.copy("data", dst)
        del dst["data/demo_1/actions"]
        dst["data/stray"] = np.zeros(3)  # a non-demo entry is passed over
    zero_scale = tmp_path / "zero-scale.hdf5"
    with h5py.File(rollouts, "r") as src, h5py.File(zero_scale, "w") as dst:
        src.copy("data", dst)
        dst["data"].attrs["env_args"] = json.dumps({"env_kwargs": {"reward_scale": 0.0}})
    for path, message in [
        (tmp_path / "missing.hdf5", "no such file"),
        (zero_scale, "reward_scale is 0.0: no reward marks a success"),
        (no_actions, "demo_1: lacks actions"),
        (not_hdf5, "not an HDF5 file"),
        (no_obs, "record rollouts with --dataset_path and --dataset_obs"),
        (short, "demo_1: object holds (3,) values a step, not 7 or more"),
    ]:
        code, out, err = run(path)
        assert code == 2 and message in err and out == "", err
    with pytest.raises(EpisodesError, match="symmetry must be above 0"):
        account(rollouts, object_symmetry_deg=0.0)
