"""``ds4d.Env`` against a file ``ds4d record`` wrote (read with h5py): the state and
observation contract bit for bit, action replay, and every bad input as a Python exception."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import h5py
import numpy as np
import pytest

import ds4d

CAMERAS = ("agentview", "robot0_eye_in_hand")


def demos(path):
    with h5py.File(path, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
        for name in sorted(f["data"], key=lambda n: int(n.split("_")[1])):
            g = f["data"][name]
            yield (
                env_args,
                int(g.attrs["seed"]),
                g["states"][()],
                g["actions"][()],
                {k: g["obs"][k][()] for k in g["obs"]},
            )


def test_set_state_then_observation_equals_the_recorded_obs_bit_for_bit(lift_images):
    env = ds4d.Env("lift", cameras=CAMERAS, camera_size=(84, 84))
    checked = 0
    for _env_args, seed, states, _actions, obs in demos(lift_images):
        env.reset(seed=seed)
        assert set(obs) == set(env.observation_keys())
        for t in range(len(states)):
            got = env.set_state(states[t])
            assert np.array_equal(env.get_state(), states[t])
            for key, recorded in obs.items():
                value = got[key]
                assert value.dtype == recorded.dtype, key
                assert value.shape == recorded.shape[1:], key
                assert value.flags.c_contiguous, key
                assert np.array_equal(value, recorded[t]), (key, t)
            checked += 1
        # observation() reads the same as set_state's return
        again = env.observation()
        assert all(np.array_equal(again[k], got[k]) for k in got)
    assert checked > 100


def test_replaying_actions_reproduces_the_recorded_states(lift_images):
    env = ds4d.Env("lift")
    for _env_args, seed, states, actions, _obs in demos(lift_images):
        env.reset(seed=seed)
        # the scripted recording starts at the reset
        assert np.array_equal(env.get_state(), states[0])
        for t, action in enumerate(actions[:-1]):
            env.step(action)
            assert np.array_equal(env.get_state(), states[t + 1]), t
        _obs, _reward, _done, info = env.step(actions[-1])
        assert info["success"]


def test_env_args_match_the_dataset(lift_images):
    env_args = next(demos(lift_images))[0]
    env = ds4d.Env("lift", cameras=CAMERAS, reward_shaping=True)
    assert env.env_args() == env_args
    assert env_args["env_version"] == ds4d.env_version()
    assert ds4d.task_from_env_name(env_args["env_name"]) == "lift"


def test_properties_and_reset_sequence():
    env = ds4d.Env("lift", seed=7, horizon=30)
    assert (env.action_dim, env.horizon, env.task, env.seed) == (7, 30, "lift", 7)
    first = env.reset()["object"]
    assert env.seed == 7
    second = env.reset()["object"]
    assert env.seed == 8
    assert not np.array_equal(first, second)
    assert np.array_equal(env.reset(seed=7)["object"], first)
    # the sequence's place can be read and set (a resumed evaluation), the episode unchanged
    assert env.next_seed == 8
    env.next_seed = 8
    assert env.seed == 7
    assert np.array_equal(env.reset()["object"], second) and env.next_seed == 9
    with pytest.raises(OverflowError):
        env.next_seed = -1
    env.reset(seed=7)
    done = False
    for _ in range(30):
        _obs, reward, done, info = env.step(np.zeros(7))
        assert reward == 0.0 and not info["success"]
    assert done and info["horizon_reached"] and info["steps"] == 30
    assert not env.is_success()


def test_render_any_camera_and_size():
    env = ds4d.Env("lift", cameras=("agentview",), camera_size=(64, 48))
    assert env.observation()["agentview_image"].shape == (64, 48, 3)
    image = env.render(height=120, width=160)
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert image.std() > 5
    side = env.render("robot0_eye_in_hand", height=32, width=32)
    assert side.shape == (32, 32, 3)
    # a camera-less env renders too (its own device)
    assert ds4d.Env("stack").render(height=40, width=40).shape == (40, 40, 3)


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(6), r"action must have shape \(7,\), got \(6,\)"),
        (np.zeros((1, 7)), r"action must have shape \(7,\), got \(1, 7\)"),
        ([0, 0, np.nan, 0, 0, 0, 0], r"action\[2\] is NaN"),
        ([0, 0, 0, 0, np.inf, 0, 0], r"action\[4\] is inf"),
    ],
)
def test_bad_actions_raise_value_error_and_change_nothing(action, message):
    env = ds4d.Env("lift")
    before = env.get_state()
    with pytest.raises(ValueError, match=message):
        env.step(action)
    assert np.array_equal(env.get_state(), before)
    assert env.step(np.zeros(7))[3]["steps"] == 1


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="no task `juggle`"):
        ds4d.Env("juggle")
    with pytest.raises(ValueError, match="unknown camera `frontview_typo`"):
        ds4d.Env("lift", cameras=("frontview_typo",))
    with pytest.raises(ValueError, match="camera_size must be positive"):
        ds4d.Env("lift", cameras=("agentview",), camera_size=(0, 84))
    with pytest.raises(ValueError, match="horizon must be at least 1"):
        ds4d.Env("lift", horizon=0)
    with pytest.raises(ValueError, match='gripper_action must be "target" or "robosuite"'):
        ds4d.Env("lift", gripper_action="sign")
    with pytest.raises(ValueError, match="could not convert string to float"):
        ds4d.Env("lift").step("forward")
    with pytest.raises(ValueError, match=r"action must have shape \(7,\), got \(\)"):
        ds4d.Env("lift").step(None)
    env = ds4d.Env("lift")
    with pytest.raises(ValueError, match="the state vector has 3 values"):
        env.set_state(np.zeros(3))
    state = env.get_state()
    state[5] = np.nan
    with pytest.raises(ValueError, match=r"states\[5\] is NaN"):
        env.set_state(state)
    with pytest.raises(ValueError, match="unknown camera `nowhere`"):
        env.render("nowhere")
    with pytest.raises(ValueError, match="bad image size"):
        env.render(height=0, width=10)
    assert env.step(np.zeros(7))[3]["steps"] == 1


def test_robosuites_gripper_action_takes_the_sign_a_quarter_range_per_step():
    # the gripper command moves 0.01 of its range per 2 ms substep toward the action's sign:
    # from the 41.7 mm start, +0.1 once closes the fingers' target by 10 mm; 0 holds it
    start = np.array(ds4d.Env("lift").reset()["robot0_gripper_qpos"])
    env = ds4d.Env("lift", gripper_action="robosuite")
    assert np.allclose(env.reset()["robot0_gripper_qpos"], start)
    for _ in range(8):
        obs = env.step([0, 0, 0, 0, 0, 0, 0.1])[0]
    closed = obs["robot0_gripper_qpos"]
    assert closed[0] < 0.001 and closed[1] > -0.001
    for _ in range(4):
        obs = env.step([0, 0, 0, 0, 0, 0, 0.0])[0]
    assert np.allclose(obs["robot0_gripper_qpos"], closed, atol=2e-4)
    # ds4d's default takes 0.1 as a target opening of 0.9 x 80 mm: each finger 18 mm out
    proportional = ds4d.Env("lift")
    proportional.reset()
    for _ in range(8):
        obs = proportional.step([0, 0, 0, 0, 0, 0, 0.1])[0]
    assert 0.017 < obs["robot0_gripper_qpos"][0] < 0.019
    # the rule travels in env_args (only when it is not the default), and robomimic's env
    # made from those env_args (a checkpoint's env_metadata) takes it back
    from ds4d.robomimic.env import EnvDS4D

    assert "gripper_action" not in proportional.env_args()["env_kwargs"]
    args = env.env_args()
    assert args["env_kwargs"]["gripper_action"] == "robosuite"
    again = EnvDS4D(args["env_name"], **args["env_kwargs"])
    again.reset()
    for _ in range(8):
        obs, *_ = again.step(np.array([0, 0, 0, 0, 0, 0, 0.1]))
    assert obs["robot0_gripper_qpos"][0] < 0.001


def test_a_task_file_by_path(tmp_path):
    task = tmp_path / "my_lift.toml"
    task.write_text(open(os.path.join(os.path.dirname(__file__), "../../tasks/lift.toml")).read())
    assert ds4d.Env(str(task)).task == "lift"
    broken = tmp_path / "broken.toml"
    broken.write_text("name = 3\n")
    with pytest.raises(ValueError, match="broken.toml"):
        ds4d.Env(str(broken))


def test_a_diverged_simulation_raises_and_the_env_resets():
    env = ds4d.Env("lift", seed=3)
    start = env.get_state()
    state = start.copy()
    # every velocity huge: the next step cannot stay finite
    state[len(state) // 2 :] = 1e30
    env.set_state(state)
    with pytest.raises(ds4d.SimulationDiverged, match="diverged") as caught:
        env.step(np.zeros(7))
    assert isinstance(caught.value, RuntimeError)
    assert env.divergences == 1
    assert np.array_equal(env.get_state(), start)
    env.reset()
    assert env.step(np.zeros(7))[3]["steps"] == 1


def test_no_gpu_adapter_is_a_clear_error_naming_lavapipe():
    code = (
        "import ds4d\n"
        "try:\n"
        "    ds4d.Env('lift', cameras=('agentview',))\n"
        "except ds4d.RendererUnavailable as e:\n"
        "    print('refused:', e)\n"
        "print('alive', ds4d.Env('lift').step([0] * 7)[3]['steps'])\n"
    )
    # a backend this machine does not have: no adapter at all
    env = dict(os.environ, WGPU_BACKEND="metal")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "refused: no GPU adapter found" in out.stdout
    assert "lavapipe" in out.stdout
    assert "alive 1" in out.stdout


def test_steps_release_the_gil():
    """Two threads stepping their own envs overlap in time only if the GIL is released."""
    envs = [ds4d.Env("lift", seed=s) for s in (0, 1)]
    spans: list[list[tuple[float, float]]] = [[], []]

    def run(k):
        for _ in range(40):
            start = time.perf_counter()
            envs[k].step(np.zeros(7))
            spans[k].append((start, time.perf_counter()))

    threads = [threading.Thread(target=run, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    overlaps = sum(1 for a in spans[0] for b in spans[1] if a[0] < b[1] and b[0] < a[1])
    assert overlaps > 0
