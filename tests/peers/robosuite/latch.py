"""robosuite's side of ``the_latch_frees_the_door_once_the_handle_turns_robosuites_1_23_rad``.

robosuite 1.5.2's Door (use_latch): the latch held at an angle (its qpos set at every step), 2 N m
on the hinge (qfrc_applied) for 1 s; prints the hinge angle reached for latch angles 1.00 to
1.44 rad either way. The door stays near shut (the tip on the frame's post) up to 1.22 rad and
swings to its 0.4 rad limit from 1.24. Run with an interpreter that has robosuite and mujoco.
"""

import mujoco
import numpy as np
import robosuite


def main() -> None:
    env = robosuite.make(
        "Door",
        robots="Panda",
        use_latch=True,
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        control_freq=20,
        horizon=1000,
        ignore_done=True,
    )
    env.reset()
    model, data = env.sim.model._model, env.sim.data._data
    hinge, latch = model.joint("Door_hinge"), model.joint("Door_latch_joint")
    start = data.qpos.copy()

    def door_angle(latch_rad: float) -> float:
        mujoco.mj_resetData(model, data)
        data.qpos[:] = start
        mujoco.mj_forward(model, data)
        for _ in range(int(1.0 / model.opt.timestep)):
            data.qpos[latch.qposadr[0]] = latch_rad
            data.qvel[latch.dofadr[0]] = 0.0
            data.qfrc_applied[:] = 0.0
            data.qfrc_applied[hinge.dofadr[0]] = 2.0
            mujoco.mj_step(model, data)
        return float(data.qpos[hinge.qposadr[0]])

    for sign in (1.0, -1.0):
        for latch_rad in np.arange(1.0, 1.45, 0.02):
            print(f"latch {sign * latch_rad:+.2f} rad: door {door_angle(sign * latch_rad):.4f} rad")


if __name__ == "__main__":
    main()
