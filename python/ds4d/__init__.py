"""ds4d from Python: the simulator of ds4d (a Franka Panda in robosuite's tasks, on Rapier)
as an environment, with robomimic's observations and robosuite's actions.

    import ds4d
    env = ds4d.Env("lift", seed=0, cameras=("agentview", "robot0_eye_in_hand"))
    obs = env.reset()
    obs, reward, done, info = env.step([0, 0, -1, 0, 0, 0, -1])

Adapters over it, each importing only what it needs: ``ds4d.robomimic`` (robomimic 0.3's
``EnvBase``, the training launcher and checkpoint evaluation) and ``ds4d.gym`` (gymnasium's
``ds4d/<Task>-v0`` environments).
"""

from ds4d._ds4d import (
    Env,
    RendererUnavailable,
    SimulationDiverged,
    __version__,
    builtin_tasks,
    env_version,
    robosuite_env_name,
)

#: The cameras of robomimic's image datasets.
DATASET_CAMERAS = ("agentview", "robot0_eye_in_hand")

__all__ = [
    "DATASET_CAMERAS",
    "Env",
    "RendererUnavailable",
    "SimulationDiverged",
    "__version__",
    "builtin_tasks",
    "env_version",
    "robosuite_env_name",
    "task_from_env_name",
]


def task_from_env_name(env_name: str) -> str:
    """The ds4d task of a dataset's ``env_name`` (robosuite's class name, ``Lift`` -> ``lift``);
    a name that is already a ds4d task (or a task file path) is returned as it is."""
    for task in builtin_tasks():
        if env_name in (task, robosuite_env_name(task)):
            return task
    return env_name
