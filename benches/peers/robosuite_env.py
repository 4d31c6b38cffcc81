"""robosuite's side of ``ds4d bench env``: env steps/s of one task and MuJoCo's bare step.

Run by ``ds4d bench env --robosuite-python PY`` with the interpreter that has robosuite
(for example ``pip install robosuite==1.5.2 mujoco==3.3.0`` in a venv of its own). Arguments:
the robosuite env name, control steps per sample, samples. Prints one JSON object.

The workload is robosuite's default: Panda, OSC_POSE, 20 Hz control, no rendering, actions drawn
uniformly from [-1, 1] with a fixed seed (the arm moves and makes contact); an episode that ends
is reset outside the timed region.
"""

import json
import statistics
import sys
import time

import mujoco
import numpy as np
import robosuite


def main() -> None:
    env_name, steps, samples = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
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
    rates, cpu_rates = [], []
    for _ in range(max(samples, 1)):
        actions = rng.uniform(low, high, size=(max(steps, 1), len(low)))
        wall, cpu = time.perf_counter(), time.process_time()
        for action in actions:
            env.step(action)
        rates.append(len(actions) / (time.perf_counter() - wall))
        cpu_rates.append(len(actions) / (time.process_time() - cpu))
        env.reset()
    # MuJoCo's own step on this task's model, from the reset state
    model, data = env.sim.model._model, env.sim.data._data
    mj_us = []
    for _ in range(max(samples, 1)):
        start = time.perf_counter()
        for _ in range(1000):
            mujoco.mj_step(model, data)
        mj_us.append((time.perf_counter() - start) * 1e3)
    print(
        json.dumps(
            {
                "env": env_name,
                "robosuite_version": robosuite.__version__,
                "mujoco_version": mujoco.__version__,
                "env_steps_per_sec": statistics.median(rates),
                "env_steps_per_sec_samples": rates,
                "cpu_env_steps_per_sec": statistics.median(cpu_rates),
                "mj_step_us": statistics.median(mj_us),
            }
        )
    )


if __name__ == "__main__":
    main()
