"""robosuite's side of ``ds4d bench env``: env steps/s of one task and MuJoCo's bare step.

Run by ``ds4d bench env --robosuite-python PY`` with the interpreter that has robosuite
(for example ``pip install robosuite==1.5.2 mujoco==3.3.0`` in a venv of its own). Arguments:
the robosuite env name and the control steps per sample. ds4d alternates its own samples with
this script's, so both sides see the same machine load: the script prints one JSON line once
the env is built (``ready``, versions), then answers each line read from stdin with one JSON
line: ``sample`` times one sample of env steps, ``mujoco`` times 1000 bare ``mj_step`` calls.
It exits at the end of its input.

The workload is robosuite's default: Panda, OSC_POSE, 20 Hz control, no rendering, actions drawn
uniformly from [-1, 1] with a fixed seed (the arm moves and makes contact); an episode that ends
is reset outside the timed region, before the reply, so that no work of robosuite's overlaps
ds4d's next sample.
"""

import json
import sys
import time

import mujoco
import numpy as np
import robosuite


def reply(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main() -> None:
    env_name, steps = sys.argv[1], max(int(sys.argv[2]), 1)
    env = robosuite.make(
        env_name,
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        control_freq=20,
        horizon=100000,
        ignore_done=True,
    )
    rng = np.random.default_rng(0)
    env.reset()
    low, high = env.action_spec
    reply(
        {
            "ready": True,
            "env": env_name,
            "robosuite_version": robosuite.__version__,
            "mujoco_version": mujoco.__version__,
        }
    )
    for line in sys.stdin:
        command = line.strip()
        if command == "sample":
            actions = rng.uniform(low, high, size=(steps, len(low)))
            wall, cpu = time.perf_counter(), time.process_time()
            for action in actions:
                env.step(action)
            rates = {
                "env_steps_per_sec": steps / (time.perf_counter() - wall),
                "cpu_env_steps_per_sec": steps / (time.process_time() - cpu),
            }
            # reset before replying: a reset after the reply (robosuite's hard reset rebuilds the
            # model, ~0.3 s) would run during ds4d's next sample and slow it on a 2-core machine
            env.reset()
            reply(rates)
        elif command == "mujoco":
            # MuJoCo's own step on this task's model, from the reset state
            model, data = env.sim.model._model, env.sim.data._data
            start = time.perf_counter()
            for _ in range(1000):
                mujoco.mj_step(model, data)
            mj_step_us = (time.perf_counter() - start) * 1e3
            env.reset()
            reply({"mj_step_us": mj_step_us})
        else:
            reply({"error": f"unknown command {command!r}"})


if __name__ == "__main__":
    main()
