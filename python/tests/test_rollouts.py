"""Batched evaluation rollouts (``ds4d.robomimic.rollouts``) against robomimic 0.3.0's own
``TrainUtils.rollout_with_stats``: the same episodes, actions and statistics, with real
robomimic policies in ds4d's simulator."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys

import numpy as np
import pytest
import robomimic.utils.file_utils as FileUtils
import robomimic.utils.train_utils as TrainUtils
import torch
from conftest import ds4d_bin
from robomimic.algo import RolloutPolicy
from robomimic.config import config_factory

import ds4d
from ds4d.robomimic import EnvDS4D
from ds4d.robomimic.bench import untrained_policy
from ds4d.robomimic.rollouts import (
    encode_tiles_once,
    rollout_with_stats,
    run_rollouts,
    unprocessing_copies,
)

LOW_DIM = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"]
CAMERAS = ["agentview_image", "robot0_eye_in_hand_image"]


class EndingEnv(EnvDS4D):
    """ds4d's Lift with one change, so that episodes end at different steps: its success comes
    at step ``3 + seed % 5`` (the task's own would need a trained policy), and the episode of
    seed ``1_000_002`` diverges at its second step. Every step's action is logged by seed."""

    log: dict[int, list[np.ndarray]] = {}

    def reset(self):
        observation = super().reset()
        self.steps = 0
        self.log[self.env.seed] = []
        return observation

    def step(self, action):
        self.log[self.env.seed].append(np.array(action, dtype=np.float64))
        self.steps += 1
        if self.env.seed == 1_000_002 and self.steps == 2:
            raise ds4d.SimulationDiverged("the test's diverging episode")
        return super().step(action)

    def is_success(self):
        return {"task": self.steps >= 3 + self.env.seed % 5}


def policy_for(dataset, rnn: bool, images: bool = False, seed: int = 0) -> RolloutPolicy:
    """A robomimic BC (or BC-RNN) policy for the dataset, untrained, its head deterministic."""
    config = config_factory("bc")
    with config.values_unlocked():
        config.algo.gmm.enabled = False
        config.algo.rnn.enabled = rnn
        config.algo.rnn.horizon = 4  # hidden state reset within an episode, at steps 0, 4, 8
        config.observation.modalities.obs.low_dim = list(LOW_DIM)
        config.observation.modalities.obs.rgb = list(CAMERAS) if images else []
        config.train.cuda = False
    return untrained_policy(config, dataset, seed)


def env_for(dataset, cls=EnvDS4D, images: bool = False):
    env_meta = FileUtils.get_env_metadata_from_dataset(dataset_path=str(dataset))
    return cls(env_meta["env_name"], use_image_obs=images, **env_meta["env_kwargs"])


@pytest.mark.parametrize("rnn", [False, True], ids=["bc", "bc_rnn"])
def test_batched_rollouts_are_robomimics_episodes(lift_low_dim, rnn):
    policy = policy_for(lift_low_dim, rnn=rnn)
    logs = {}
    actions = {}
    envs = {}
    for batch in (None, 3):
        EndingEnv.log = {}
        env = env_for(lift_low_dim, EndingEnv)
        kwargs = dict(policy=policy, envs={"Lift": env}, horizon=12, num_episodes=7)
        if batch is None:
            stats, videos = TrainUtils.rollout_with_stats(**kwargs, terminate_on_success=True)
        else:
            stats, videos = rollout_with_stats(
                **kwargs, terminate_on_success=True, batch_size=batch
            )
        assert videos == {}
        logs[batch], actions[batch], envs[batch] = stats["Lift"], dict(EndingEnv.log), env
    seeds = list(range(1_000_000, 1_000_007))
    assert sorted(actions[3]) == sorted(actions[None]) == seeds
    # episodes end at 3..7 steps by seed, the diverging one at step 2: batches shrink as they go
    lengths = [len(actions[None][s]) for s in seeds]
    assert lengths == [3, 4, 2, 6, 7, 3, 4]
    for seed in seeds:
        np.testing.assert_allclose(
            np.stack(actions[3][seed]), np.stack(actions[None][seed]), atol=1e-5, err_msg=seed
        )
    for key in ("Return", "Horizon", "Success_Rate"):
        assert logs[3][key] == pytest.approx(logs[None][key]), key
    assert logs[3]["Success_Rate"] == pytest.approx(6 / 7)
    assert logs[3]["Horizon"] == pytest.approx(np.mean(lengths))
    assert logs[3]["Time_Episode"] > 0
    # the evaluation env stands at the same next seed as after robomimic's loop
    assert envs[3].env.next_seed == envs[None].env.next_seed == 1_000_007
    assert len(envs[3].rollout_copies) == 2


def test_batched_image_rollouts_match_one_by_one(lift_images):
    """Images through robomimic's ResNet-18 encoders: the stacked batch gives each episode the
    actions it gets alone (both cameras rendered by ds4d at every step)."""
    policy = policy_for(lift_images, rnn=False, images=True)
    per_episode = {}
    for batch in (1, 3):
        EndingEnv.log = {}
        env = env_for(lift_images, EndingEnv, images=True)
        episodes = run_rollouts(policy, env, horizon=4, num_episodes=3, batch_size=batch)
        per_episode[batch] = (episodes, dict(EndingEnv.log))
    for seed in range(1_000_000, 1_000_003):
        np.testing.assert_allclose(
            np.stack(per_episode[3][1][seed]), np.stack(per_episode[1][1][seed]), atol=1e-5
        )
    assert [e["Horizon"] for e in per_episode[3][0]] == [4, 4, 2]


def test_recorded_image_rollouts_act_as_unrecorded(lift_images):
    """Recording observations (``record_obs``, as ``eval --dataset_obs``) changes nothing the
    policy sees: the same actions at every step as without recording, inside
    ``unprocessing_copies``; robomimic's own image unprocessing scales the frame it is given in
    place, which outside the context changes every action from the second step on."""
    policy = policy_for(lift_images, rnn=False, images=True)
    actions, trajectories = {}, {}
    for mode in ("plain", "recorded", "robomimic's unprocessing"):
        EndingEnv.log = {}
        env = env_for(lift_images, EndingEnv, images=True)
        kept = trajectories.setdefault(mode, [])
        record = kept.append if mode != "plain" else None
        copies = unprocessing_copies() if mode == "recorded" else contextlib.nullcontext()
        with copies:
            run_rollouts(policy, env, 4, 3, batch_size=3, record=record, record_obs=True)
        actions[mode] = dict(EndingEnv.log)
    for seed in range(1_000_000, 1_000_003):
        np.testing.assert_array_equal(
            np.stack(actions["recorded"][seed]), np.stack(actions["plain"][seed])
        )
    changed = np.stack(actions["robomimic's unprocessing"][1_000_000])
    np.testing.assert_array_equal(changed[0], np.stack(actions["plain"][1_000_000])[0])
    assert np.abs(changed[1:] - np.stack(actions["plain"][1_000_000])[1:]).max() > 1e-3
    # the recorded frames: uint8, channels last, the env's own images
    first = trajectories["recorded"][0]
    frames = first["obs"]["agentview_image"]
    assert frames.dtype == np.uint8 and frames.shape == (4, 84, 84, 3)
    env = env_for(lift_images, images=True)
    env.env.next_seed = 1_000_000
    np.testing.assert_array_equal(frames[0], env.env.reset()["agentview_image"])
    np.testing.assert_array_equal(first["next_obs"]["agentview_image"][:-1], frames[1:])
    # the diverging episode keeps its one finished transition, as robomimic's rollout does
    assert [len(t["actions"]) for t in trajectories["recorded"]] == [4, 4, 1]
    assert [t["initial_state_dict"]["seed"] for t in trajectories["recorded"]] == [
        1_000_000,
        1_000_001,
        1_000_002,
    ]


def test_bcq_encodes_each_image_once_and_chooses_the_same_actions(lift_images):
    """BCQ tiles an observation 100 times before its three networks; inside
    ``encode_tiles_once`` each image encoder sees each distinct image once, and the chosen
    actions are the same for the same random draws."""
    config = config_factory("bcq")
    with config.values_unlocked():
        config.observation.modalities.obs.low_dim = list(LOW_DIM)
        config.observation.modalities.obs.rgb = list(CAMERAS)
        config.train.cuda = False
    model = untrained_policy(config, lift_images).policy
    n = config.algo.critic.num_action_samples_rollout
    assert n == 100
    rows: list[int] = []
    cores = [m for m in model.nets.modules() if type(m).__name__ == "VisualCore"]
    assert len(cores) >= 6  # two cameras in each of the action sampler, actor and critic
    for core in cores:  # the ResNet-18 inside each encoder: what it is given
        core.backbone.register_forward_pre_hook(lambda _m, args: rows.append(args[0].shape[0]))
    obs = {k: torch.rand(3, *shape) for k, shape in model.obs_key_shapes.items()}
    with torch.no_grad():
        torch.manual_seed(1)
        tiled = model.get_action(obs)
        seen_tiled, rows[:] = list(rows), []
        with encode_tiles_once(model):
            torch.manual_seed(1)
            once = model.get_action(obs)
        seen_once, rows[:] = list(rows), []
        # nothing stays patched after the context
        torch.manual_seed(1)
        again = model.get_action(obs)
    assert set(seen_tiled) == {3 * n} and set(seen_once) == {3}
    assert rows == seen_tiled
    np.testing.assert_allclose(once.numpy(), tiled.numpy(), atol=1e-5)
    np.testing.assert_array_equal(again.numpy(), tiled.numpy())
    assert all("forward" not in core.__dict__ for core in cores)


def test_other_policies_and_bad_batches(lift_low_dim):
    policy = policy_for(lift_low_dim, rnn=False)
    env = env_for(lift_low_dim)
    with pytest.raises(ValueError, match="at least 1"):
        rollout_with_stats(policy, {"Lift": env}, horizon=3, num_episodes=2, batch_size=0)
    # batch 1 is robomimic's own loop; the env's seeds advance the same way
    stats, _ = rollout_with_stats(policy, {"Lift": env}, horizon=3, num_episodes=2, batch_size=1)
    assert stats["Lift"]["Horizon"] == 3 and env.env.next_seed == 1_000_002
    assert env.rollout_copies == []
    # what has no batched path is refused by name rather than run wrongly
    with pytest.raises(ValueError, match="BC and BCQ families on EnvDS4D, not BC on object"):
        run_rollouts(policy, object(), horizon=3, num_episodes=2)


def test_rollout_bench_reports_both_loops(tmp_path):
    """``python -m ds4d.bench --rollouts`` (the speed itself is the benchmark's, not a test's):
    both policies, both loops timed, a JSON report on stdout alone."""
    run = subprocess.run(
        [sys.executable, "-m", "ds4d.bench", "--rollouts", "--json", "--bin", str(ds4d_bin())]
        + ["--samples", "1", "--episodes", "2", "--horizon", "2", "--batch", "2"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout)
    assert set(report["policies"]) == {"bc", "bc_rnn"}
    for policy in report["policies"].values():
        assert policy["robomimic_ms_per_step"] > 0 and policy["batched_ms_per_step"] > 0
        assert len(policy["robomimic_s"]) == len(policy["batched_s"]) == 1
