"""ds4d.gym: the ds4d/<Task>-v0 environments pass gymnasium's checker, their spaces match
their observations, seeding is reproducible, and they run in an AsyncVectorEnv."""

import os
import subprocess
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import ds4d  # noqa: E402
import ds4d.gym  # noqa: E402

IDS = {
    "lift": "ds4d/Lift-v0",
    "stack": "ds4d/Stack-v0",
    "pick_place_can": "ds4d/PickPlaceCan-v0",
    "nut_assembly_square": "ds4d/NutAssemblySquare-v0",
    "nut_assembly_round": "ds4d/NutAssemblyRound-v0",
    "door": "ds4d/Door-v0",
}

#: check_env's warnings that are expected: unbounded state observations (robosuite's own gym
#: wrapper uses infinite bounds too) and checking a wrapped env.
EXPECTED_WARNINGS = ("is -infinity", "is infinity", "different from the unwrapped")

PIXELS = {"obs_type": "pixels_agent_pos", "camera_size": (84, 84)}


@contextmanager
def no_unexpected_warnings() -> Iterator[None]:
    """Fails on any warning but the expected ones: gymnasium's passive checker only warns
    (an observation outside its space, a wrong dtype), so a warning is a failure here."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    unexpected = [
        str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)
    ]
    assert not unexpected, unexpected


def test_every_builtin_task_is_registered_with_its_horizon() -> None:
    assert set(ds4d.builtin_tasks()) == set(IDS)
    for task, env_id in IDS.items():
        spec = gymnasium.spec(env_id)
        assert spec.kwargs == {"task": task}
        assert spec.max_episode_steps == ds4d.Env(task).horizon
        assert ds4d.gym.env_id(task) == env_id
        assert ds4d.Env(task).description


def test_register_envs_again_is_silent() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds4d.gym.register_envs()
        ds4d.gym.register_envs()


@pytest.mark.parametrize("task", list(IDS))
def test_check_env_state(task: str) -> None:
    env = gymnasium.make(IDS[task])
    with no_unexpected_warnings():
        check_env(env.unwrapped)
        if task == "lift":
            check_env(env)
    assert env.unwrapped.task_description == ds4d.Env(task).description
    assert env.unwrapped.metadata["task_description"] == env.unwrapped.task_description
    env.close()


@pytest.mark.parametrize("task", ["lift", "door"])
def test_check_env_pixels_agent_pos(task: str) -> None:
    env = gymnasium.make(IDS[task], **PIXELS)
    with no_unexpected_warnings():
        check_env(env.unwrapped)
    env.close()


def test_spaces_and_dtypes_match_the_observation() -> None:
    env = gymnasium.make("ds4d/Stack-v0")
    obs, _ = env.reset(seed=3)
    raw = ds4d.Env("stack").reset(seed=3)
    assert list(env.observation_space.keys()) == sorted(obs)
    assert set(obs) == {k for k in raw if not k.endswith("_image")}
    for key, value in obs.items():
        space = env.observation_space[key]
        assert value.dtype == space.dtype == np.float64
        assert value.shape == space.shape == raw[key].shape
        np.testing.assert_array_equal(value, raw[key])
    assert env.action_space == gymnasium.spaces.Box(-1, 1, (7,), np.float32)
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert env.metadata["render_fps"] == 20

    env = gymnasium.make("ds4d/Lift-v0", **PIXELS, cameras=("agentview", "robot0_eye_in_hand"))
    obs, _ = env.reset(seed=3)
    raw = ds4d.Env("lift", cameras=("agentview", "robot0_eye_in_hand")).reset(seed=3)
    assert set(obs) == {"pixels", "agent_pos"}
    assert set(obs["pixels"]) == {"agentview", "robot0_eye_in_hand"}
    for camera, image in obs["pixels"].items():
        space = env.observation_space["pixels"][camera]
        assert image.dtype == space.dtype == np.uint8
        assert image.shape == space.shape == (84, 84, 3)
        np.testing.assert_array_equal(image, raw[f"{camera}_image"])
    agent_pos = obs["agent_pos"]
    assert agent_pos.dtype == env.observation_space["agent_pos"].dtype == np.float64
    assert agent_pos.shape == env.observation_space["agent_pos"].shape == (9,)
    np.testing.assert_array_equal(
        agent_pos,
        np.concatenate([raw["robot0_eef_pos"], raw["robot0_eef_quat"], raw["robot0_gripper_qpos"]]),
    )
    assert obs in env.observation_space


def test_reset_seed_is_reproducible_and_unseeded_resets_differ() -> None:
    env = gymnasium.make("ds4d/Lift-v0")
    other = gymnasium.make("ds4d/Lift-v0")
    first, info = env.reset(seed=7)
    assert info["seed"] == 7
    again, _ = other.reset(seed=7)
    np.testing.assert_array_equal(first["object"], again["object"])
    np.testing.assert_array_equal(first["robot0_joint_pos"], again["robot0_joint_pos"])
    # reset() after a seeded reset: a fresh episode each time, the same sequence in both envs
    for _ in range(2):
        obs, info = env.reset()
        obs_other, info_other = other.reset()
        assert info["seed"] == info_other["seed"] != 7
        np.testing.assert_array_equal(obs["object"], obs_other["object"])
        assert not np.array_equal(obs["object"], first["object"])
        first = obs
    # the same actions from the same seed give the same trajectory
    actions = np.random.default_rng(0).uniform(-1, 1, (3, 7)).astype(np.float32)
    for e in (env, other):
        e.reset(seed=11)
    for action in actions:
        a = env.step(action)
        b = other.step(action)
        np.testing.assert_array_equal(a[0]["robot0_eef_pos"], b[0]["robot0_eef_pos"])
        assert a[1:4] == b[1:4]


def test_step_info_and_horizon() -> None:
    env = gymnasium.make("ds4d/Lift-v0", horizon=3)
    env.reset(seed=0)
    for step in range(1, 4):
        obs, reward, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
        assert obs in env.observation_space
        assert isinstance(reward, float)
        assert info["is_success"] is False and info["diverged"] is False
        assert terminated is False
        assert truncated is (step == 3)
        assert info["steps"] == step and info["seed"] == 0
    assert env.unwrapped.ds4d_env.horizon == 3


def test_bad_action_raises_and_the_env_still_works() -> None:
    env = gymnasium.make("ds4d/Lift-v0")
    env.reset(seed=0)
    for bad in (np.zeros(6), np.zeros((1, 7)), np.full(7, np.nan)):
        with pytest.raises(ValueError):
            env.step(bad)
    assert env.unwrapped.ds4d_env.steps == 0
    obs, _, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert obs in env.observation_space and info["steps"] == 1


def test_a_scripted_demo_replays_and_terminates_on_success(tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    binary = Path(os.environ.get("DS4D_BIN", Path(__file__).parents[2] / "target/release/ds4d"))
    if not binary.exists():
        pytest.skip(f"no ds4d binary at {binary} to record a demo with")
    out = tmp_path / "lift.hdf5"
    args = ["record", "--task", "lift", "--policy", "scripted", "--episodes", "1"]
    subprocess.run([binary, *args, "--seed", "4", "--out", out], check=True, capture_output=True)
    with h5py.File(out) as f:
        demo = f["data/demo_0"]
        assert demo.attrs["success"] == 1
        actions, rewards = demo["actions"][:], demo["rewards"][:]
        first = {k: demo["obs"][k][0] for k in demo["obs"]}
        last = {k: demo["next_obs"][k][-1] for k in demo["next_obs"]}
    env = gymnasium.make("ds4d/Lift-v0", reward_shaping=True)  # the recorder's rewards
    obs, _ = env.reset(seed=4)
    for key, value in first.items():
        np.testing.assert_array_equal(obs[key], value)
    for t, action in enumerate(actions):  # float64: the recorded actions exactly
        obs, reward, terminated, truncated, info = env.step(action)
        assert reward == rewards[t]
        assert terminated is (t == len(actions) - 1) and truncated is False
    assert info["is_success"] and info["success_held"]
    for key, value in last.items():
        np.testing.assert_array_equal(obs[key], value)


class _Scripted:
    """The real ds4d.Env with `step` replaced, for outcomes a short test cannot reach."""

    def __init__(self, env: Any, step: Any) -> None:
        self._env = env
        self.step = step

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)


def test_success_held_terminates() -> None:
    env = gymnasium.make("ds4d/Lift-v0")
    env.reset(seed=0)
    real = env.unwrapped.ds4d_env

    def held(action: np.ndarray) -> tuple:
        obs, _, done, info = real.step(action)
        return obs, 1.0, done, {**info, "success": True, "success_held": True}

    env.unwrapped._env = _Scripted(real, held)
    _, reward, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
    assert (reward, terminated, truncated, info["is_success"]) == (1.0, True, False, True)


def test_divergence_truncates_the_episode() -> None:
    env = gymnasium.make("ds4d/Lift-v0")
    last, _ = env.reset(seed=0)
    real = env.unwrapped.ds4d_env

    def diverge(action: np.ndarray) -> tuple:
        raise ds4d.SimulationDiverged("lift: the simulation diverged")

    env.unwrapped._env = _Scripted(real, diverge)
    obs, reward, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
    assert (reward, terminated, truncated) == (0.0, False, True)
    assert info["diverged"] is True and info["is_success"] is False
    assert obs is last
    env.unwrapped._env = real
    obs, _ = env.reset()
    assert obs in env.observation_space


def test_render() -> None:
    env = gymnasium.make("ds4d/Door-v0", render_size=(64, 96))
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (64, 96, 3) and image.dtype == np.uint8 and image.any()
    env = gymnasium.make("ds4d/Door-v0", render_mode=None)
    env.reset(seed=0)
    assert env.render() is None


def test_bad_arguments_raise_value_error() -> None:
    for kwargs in ({"obs_type": "pixels"}, {**PIXELS, "cameras": ()}, {"cameras": ("nope",)}):
        with pytest.raises(ValueError):
            gymnasium.make("ds4d/Lift-v0", **{"obs_type": "pixels_agent_pos", **kwargs})
    with pytest.raises(ValueError, match="gripper_action"):
        gymnasium.make("ds4d/Lift-v0", gripper_action="sign")


def test_robosuites_gripper_rule_passes_through() -> None:
    # robosuite's rule: +0.1 moves the fingers' target a quarter of the range toward closed;
    # the opening target half-closes them at once
    fingers = {}
    for rule in ("target", "robosuite"):
        env = gymnasium.make("ds4d/Lift-v0", render_mode=None, gripper_action=rule)
        assert env.unwrapped.ds4d_env.gripper_action == rule
        env.reset(seed=3)
        action = np.zeros(7, np.float32)
        action[6] = 0.1
        for _ in range(3):
            env.step(action)
        qpos = env.unwrapped.ds4d_env.observation()["robot0_gripper_qpos"]
        fingers[rule] = abs(float(qpos[0]))
        env.close()
    # 3 x 0.25 from the start's -0.04 is 0.71 closed: 5.8 mm a finger; 0.1 closed: 18 mm
    assert fingers["robosuite"] < 0.012 < fingers["target"], fingers


@pytest.mark.parametrize("context", ["fork", "spawn"])
def test_async_vector_env_steps(context: str) -> None:
    # fork: the workers inherit this process's renderer and registry; spawn: they import anew
    envs = gymnasium.make_vec(
        "ds4d/Lift-v0",
        num_envs=2,
        vectorization_mode="async",
        vector_kwargs={"context": context},
        **PIXELS,
        cameras=("agentview",),
    )
    try:
        obs, info = envs.reset(seed=5)
        assert list(info["seed"]) == [5, 6]
        assert obs["pixels"]["agentview"].shape == (2, 84, 84, 3)
        assert not np.array_equal(obs["agent_pos"][0], obs["agent_pos"][1])
        for _ in range(3):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert obs in envs.observation_space
        assert obs["agent_pos"].shape == (2, 9) and obs["agent_pos"].dtype == np.float64
        assert reward.shape == terminated.shape == truncated.shape == (2,)
        assert list(info["steps"]) == [3, 3] and info["is_success"].dtype == bool
    finally:
        envs.close()


def test_module_form_registers_in_a_fresh_process() -> None:
    # gymnasium 1.x reads no plugin entry points: its "module:id" form imports ds4d.gym itself
    script = """
import sys
import gymnasium
gymnasium.make("ds4d.gym:ds4d/Stack-v0").reset(seed=0)
assert "ds4d.gym" in sys.modules
print("ok")
"""
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr
