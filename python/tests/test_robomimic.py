"""robomimic 0.3.0 (the real package) over ds4d: ``EnvDS4D``'s contract, ``register()``'s
routing, and a BC run through the launcher whose rollouts run in ds4d, then its checkpoint
evaluated through ``ds4d.robomimic.eval``."""

from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
import robomimic.envs.env_base as EB
import robomimic.utils.env_utils as EnvUtils
import robomimic.utils.file_utils as FileUtils
import robomimic.utils.obs_utils as ObsUtils
from robomimic.utils.dataset import SequenceDataset

import ds4d
from ds4d.robomimic import EnvDS4D, is_ds4d_env_meta, register, unregister


@pytest.fixture
def registered():
    register()
    yield
    unregister()


def env_meta_of(path):
    return FileUtils.get_env_metadata_from_dataset(dataset_path=str(path))


def test_register_routes_ds4d_metas_and_hands_the_rest_to_robomimic(lift_images, registered):
    env_meta = env_meta_of(lift_images)
    assert is_ds4d_env_meta(env_meta)
    assert EnvUtils.get_env_class(env_meta=env_meta) is EnvDS4D
    env = EnvUtils.create_env_from_metadata(env_meta=env_meta, use_image_obs=True)
    assert isinstance(env, EnvDS4D) and isinstance(env, EB.EnvBase)
    assert EnvUtils.get_env_class(env=env) is EnvDS4D
    # anything else still goes to robomimic's own code: robosuite is not installed here
    robosuite_meta = dict(env_meta, env_version="1.4.1")
    with pytest.raises(ImportError, match="mujoco_py|robosuite"):
        EnvUtils.create_env_from_metadata(env_meta=robosuite_meta)


def test_unregister_restores_robomimic():
    original = EnvUtils.get_env_class
    register()
    register()  # idempotent
    assert EnvUtils.get_env_class is not original
    unregister()
    assert EnvUtils.get_env_class is original


def test_env_contract(lift_images, registered):
    env_meta = env_meta_of(lift_images)
    ObsUtils.initialize_obs_utils_with_obs_specs(
        {
            "obs": {
                "low_dim": ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"],
                "rgb": ["agentview_image", "robot0_eye_in_hand_image"],
            }
        }
    )
    env = EnvUtils.create_env_from_metadata(env_meta=env_meta, use_image_obs=True)
    assert env.action_dimension == 7
    assert env.name == "Lift"
    assert env.type == EB.EnvType.ROBOSUITE_TYPE
    assert env.version == env_meta["env_version"]
    assert env.rollout_exceptions == (ds4d.SimulationDiverged,)
    obs = env.reset()
    image = obs["agentview_image"]
    assert image.shape == (3, 84, 84) and image.dtype == np.float32
    assert 0.0 <= image.min() and image.max() <= 1.0
    assert obs["robot0_eef_pos"].shape == (3,)
    obs, reward, done, info = env.step(np.zeros(7))
    assert isinstance(reward, float) and done is False and "success" in info
    assert env.is_success() == {"task": False}
    # the dataset was recorded with shaped rewards: the reach term, as step reported it
    assert env_meta["env_kwargs"]["reward_shaping"] is True
    assert env.get_reward() == reward > 0.0
    assert env.is_done() is False
    state = env.get_state()
    assert set(state) == {"states", "seed"}
    frame = env.render(mode="rgb_array", height=64, width=80, camera_name="agentview")
    assert frame.shape == (64, 80, 3) and frame.dtype == np.uint8
    with pytest.raises(NotImplementedError):
        env.render(mode="human")
    with pytest.raises(NotImplementedError):
        env.get_goal()
    # the state of a recorded demo, with its seed: the recorded observation again
    with h5py.File(lift_images, "r") as f:
        demo = f["data/demo_1"]
        restored = env.reset_to({"states": demo["states"][5], "seed": int(demo.attrs["seed"])})
        assert np.array_equal(restored["object"], demo["obs/object"][5])
        recorded = demo["obs/agentview_image"][5]
    assert np.allclose(restored["agentview_image"], recorded.transpose(2, 0, 1) / 255.0)
    assert env.reset_to({"seed": 4}) is None and env.env.seed == 4
    # serialize() is an env_meta that builds the same env again
    again = EnvUtils.create_env_from_metadata(env_meta=env.serialize(), use_image_obs=True)
    assert isinstance(again, EnvDS4D) and again.serialize() == env.serialize()


def test_data_processing_env_keeps_raw_images(lift_images, registered):
    env = EnvUtils.create_env_for_data_processing(
        env_meta=env_meta_of(lift_images),
        camera_names=["agentview"],
        camera_height=32,
        camera_width=32,
        reward_shaping=False,
    )
    obs = env.reset()
    assert obs["agentview_image"].shape == (32, 32, 3)
    assert obs["agentview_image"].dtype == np.uint8


def test_bad_env_kwargs_are_refused(lift_images):
    env_meta = env_meta_of(lift_images)
    with pytest.raises(ValueError, match="unknown env_kwargs"):
        EnvDS4D("Lift", **dict(env_meta["env_kwargs"], gripper_types="Robotiq"))
    with pytest.raises(ValueError, match="OSC_POSE"):
        EnvDS4D("Lift", controller_configs={"type": "JOINT_VELOCITY"})
    with pytest.raises(ValueError, match="no on-screen viewer"):
        EnvDS4D("Lift", render=True)


def bc_config(tmp_path, dataset):
    """robomimic's BC defaults, shrunk: 2 epochs of 20 steps, 2 rollouts of 60 steps each."""
    from robomimic.config import config_factory

    config = config_factory("bc")
    with config.values_unlocked():
        config.experiment.name = "bc_ds4d"
        config.experiment.validate = False
        config.experiment.epoch_every_n_steps = 20
        config.experiment.rollout.enabled = True
        config.experiment.rollout.n = 2
        config.experiment.rollout.horizon = 60
        config.experiment.rollout.rate = 1
        config.experiment.save.enabled = True
        config.experiment.save.every_n_epochs = 1
        config.experiment.render_video = False
        config.train.data = str(dataset)
        config.train.output_dir = str(tmp_path / "runs")
        config.train.num_epochs = 2
        config.train.num_data_workers = 0
        config.train.hdf5_cache_mode = "all"
        config.train.cuda = False
        config.observation.modalities.obs.low_dim = [
            "robot0_eef_pos",
            "robot0_eef_quat",
            "robot0_gripper_qpos",
            "object",
        ]
    path = tmp_path / "bc.json"
    path.write_text(json.dumps(config, indent=2))
    return path


def test_bc_trains_through_the_launcher_and_its_checkpoint_evaluates(tmp_path, lift_low_dim):
    config = bc_config(tmp_path, lift_low_dim)
    run = subprocess.run(
        [sys.executable, "-m", "ds4d.robomimic.train", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    assert 'Created ds4d environment EnvDS4D(ds4d.Env(task="lift"' in log
    assert "Success_Rate" in log
    assert "finished run successfully!" in log
    checkpoints = sorted((tmp_path / "runs").glob("bc_ds4d/*/models/*.pth"))
    assert checkpoints, log[-2000:]
    out = tmp_path / "eval.json"
    rollouts = tmp_path / "rollouts.hdf5"
    evaluation = subprocess.run(
        [sys.executable, "-m", "ds4d.robomimic.eval", "--agent", str(checkpoints[-1])]
        + ["--n", "2", "--horizon", "40", "--json", str(out)]
        + ["--dataset_path", str(rollouts), "--dataset_obs"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert evaluation.returncode == 0, (evaluation.stdout + evaluation.stderr)[-4000:]
    result = json.loads(out.read_text())
    assert result["n"] == 2 and len(result["episodes"]) == 2
    assert 0.0 <= result["Success_Rate"] <= 1.0
    assert result["env_version"] == ds4d.env_version()
    assert all(e["Horizon"] <= 40 for e in result["episodes"])
    # the same episodes two at a time (ds4d.robomimic.rollouts): BC's head is deterministic
    batched_out = tmp_path / "eval-batched.json"
    batched_rollouts = tmp_path / "rollouts-batched.hdf5"
    batched = subprocess.run(
        [sys.executable, "-m", "ds4d.robomimic.eval", "--agent", str(checkpoints[-1])]
        + ["--n", "2", "--horizon", "40", "--batch", "2", "--json", str(batched_out)]
        + ["--dataset_path", str(batched_rollouts), "--dataset_obs"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert batched.returncode == 0, (batched.stdout + batched.stderr)[-4000:]
    batched_result = json.loads(batched_out.read_text())
    assert batched_result["batch"] == 2 and result["batch"] == 1
    for one, two in zip(result["episodes"], batched_result["episodes"], strict=True):
        assert two["Horizon"] == one["Horizon"] and two["Success_Rate"] == one["Success_Rate"]
        assert two["Return"] == pytest.approx(one["Return"])
    check_rollout_datasets(rollouts, batched_rollouts, result["episodes"])
    # the per-episode account reads the real file (its measures: test_episodes.py)
    from ds4d.experiments.episodes import account

    told = account(rollouts)
    assert told["n"] == 2 and told["env_versions"] == [ds4d.env_version()]
    for mine, theirs in zip(told["episodes"], result["episodes"], strict=True):
        assert mine["steps"] == theirs["Horizon"]
        assert mine["success"] == (theirs["Success_Rate"] == 1.0)
        assert mine["hand_object_xy_m"] >= 0.0 and -45.0 <= mine["yaw_error_deg"] < 45.0


def check_rollout_datasets(rollouts, batched_rollouts, episodes):
    """The evaluations' ``--dataset_path`` files: robomimic's run_trained_agent layout, the
    same trajectories one by one and batched, each replaying from its seed and actions, and
    read by robomimic's own SequenceDataset."""
    assert not rollouts.with_name(rollouts.name + ".part").exists()
    with h5py.File(rollouts, "r") as one, h5py.File(batched_rollouts, "r") as two:
        assert sorted(one["data"]) == sorted(two["data"]) == ["demo_0", "demo_1"]
        env_args = json.loads(one["data"].attrs["env_args"])
        assert is_ds4d_env_meta(env_args) and env_args["env_version"] == ds4d.env_version()
        register()
        try:
            replay = EnvUtils.create_env_from_metadata(env_meta=env_args, use_image_obs=False)
        finally:
            unregister()
        total = 0
        for i, episode in enumerate(episodes):
            a, b = one[f"data/demo_{i}"], two[f"data/demo_{i}"]
            steps = int(episode["Horizon"])
            assert a.attrs["num_samples"] == b.attrs["num_samples"] == steps
            assert a.attrs["seed"] == b.attrs["seed"] == 1_000_000 + i
            # batched and single forward passes round differently (float32): close, not equal
            for key, atol in (("actions", 1e-4), ("states", 1e-3), ("rewards", 1e-3)):
                assert a[key].shape == b[key].shape and a[key].shape[0] == steps, key
                np.testing.assert_allclose(a[key][()], b[key][()], atol=atol, err_msg=key)
            np.testing.assert_array_equal(a["dones"][()], b["dones"][()])
            assert a["actions"].shape == (steps, 7)
            assert float(a["rewards"][()].sum()) == pytest.approx(episode["Return"])
            for part in ("obs", "next_obs"):
                assert set(a[part]) == set(b[part]) and "object" in a[part]
                for key in a[part]:
                    assert a[part][key].shape[0] == steps
            # next_obs is the step's successor, the next step's obs
            np.testing.assert_array_equal(a["next_obs/object"][:-1], a["obs/object"][1:])
            total += steps
            # each trajectory replays: its seed's episode, its actions, its states
            replay.env.reset(seed=int(a.attrs["seed"]))
            np.testing.assert_array_equal(replay.get_state()["states"], a["states"][0])
            for t in range(steps - 1):
                replay.step(a["actions"][t])
                np.testing.assert_allclose(
                    replay.get_state()["states"], a["states"][t + 1], atol=1e-9
                )
        assert one["data"].attrs["total"] == total
    # robomimic reads the file as a dataset
    ObsUtils.initialize_obs_utils_with_obs_specs(
        {"obs": {"low_dim": ["robot0_eef_pos", "object"], "rgb": []}}
    )
    dataset = SequenceDataset(
        hdf5_path=str(rollouts),
        obs_keys=("robot0_eef_pos", "object"),
        dataset_keys=("actions", "rewards", "dones"),
        load_next_obs=True,
        seq_length=1,
    )
    assert len(dataset) == total
    assert dataset[0]["actions"].shape == (1, 7)


def test_launcher_refuses_a_missing_config(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "ds4d.robomimic.train", "--config", str(tmp_path / "none.json")],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2 and "none.json" in run.stderr


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--dataset_obs"], "--dataset_obs needs --dataset_path"),
        (["--dataset_path", "{tmp}/missing/out.hdf5"], "does not exist"),
        (["--dataset_path", "{tmp}"], "is a folder, not a file"),
    ],
)
def test_eval_refuses_a_dataset_path_it_cannot_write(tmp_path, extra, message):
    extra = [arg.replace("{tmp}", str(tmp_path)) for arg in extra]
    run = subprocess.run(
        [sys.executable, "-m", "ds4d.robomimic.eval", "--agent", str(tmp_path / "none.pth")]
        + extra,
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2 and message in run.stderr, run.stderr
    assert not list(tmp_path.iterdir())
