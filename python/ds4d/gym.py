"""gymnasium environments over :class:`ds4d.Env`: ``ds4d/<Task>-v0`` for every built-in task
(``ds4d/Lift-v0``, ``ds4d/Stack-v0``, ``ds4d/PickPlaceCan-v0``, ``ds4d/NutAssemblySquare-v0``,
``ds4d/NutAssemblyRound-v0``, ``ds4d/Door-v0``).

    import gymnasium
    import ds4d.gym  # registers the ids
    env = gymnasium.make("ds4d/Lift-v0", obs_type="pixels_agent_pos")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

gymnasium 1.x loads no plugins by itself (it dropped entry points in 1.0), so either import
``ds4d.gym`` first (as LeRobot does with ``gym_pusht``) or name the module in the id:
``gymnasium.make("ds4d.gym:ds4d/Lift-v0")``.

What an episode is:

- **action**: ``Box(-1, 1, (7,), float32)``, robosuite's normalised delta (dx dy dz x 0.05 m,
  axis-angle x 0.5 rad, gripper -1 open .. +1 closed); any float array of shape (7,) is taken
  (cast to float64; a wrong shape or a non-finite value raises ``ValueError`` and changes
  nothing).
- **observation**: ``obs_type="state"``: a ``Dict`` of robomimic's low-dim keys
  (``robot0_eef_pos``, ..., ``object``), each ``Box(-inf, inf, (n,), float64)``.
  ``obs_type="pixels_agent_pos"`` (LeRobot's gym_pusht / gym_aloha convention): ``pixels``, a
  ``Dict`` of camera name -> ``Box(0, 255, (H, W, 3), uint8)`` for ``cameras`` at
  ``camera_size`` (height, width), and ``agent_pos``, ``Box(-inf, inf, (9,), float64)``: eef
  position (3), eef quaternion xyzw (4), gripper finger positions (2).
- **reward**: the task's sparse reward (1 while the success check holds), or its staged reward
  with ``reward_shaping=True``.
- **terminated**: the success check has held for the task's ``success_hold_steps`` consecutive
  steps (10; ``info["success_held"]``), the end ds4d's recorder and robosuite's demonstration
  collection use, so a box lifted for one step and dropped does not end the episode.
  ``info["is_success"]`` is the success check of that step (what LeRobot's evaluation reads from
  the last step); an evaluator that stops at the first success, as robomimic's rollouts do,
  stops on ``info["is_success"]``.
- **truncated**: the task's horizon reached (``max_episode_steps`` of the registered id = the
  task's ``horizon_steps``; the unwrapped env truncates there too, or at ``horizon=``), or the
  simulation diverged: then ``info["diverged"]`` is True, the reward 0, the observation the last
  good one, and the next ``reset()`` starts a fresh episode.
- **seeding**: ``reset(seed=s)`` starts ds4d's episode ``s`` (the same placement as
  ``ds4d.Env(task).reset(seed=s)`` and a dataset demo recorded with seed ``s``) and seeds
  ``np_random``; ``reset()`` without a seed draws the next episode's seed from ``np_random``,
  so successive episodes differ and a seeded sequence of resets repeats.
- **render**: ``render_mode="rgb_array"``: ``render()`` is the ``agentview`` camera at
  ``render_size`` (height, width), an (H, W, 3) uint8 array.

``info`` carries ds4d's step info (``success``, ``success_held``, ``horizon_reached``,
``steps``, ``seed``) with ``is_success`` and ``diverged``. ``task_description`` (also in
``metadata``) is the task's instruction in English; ``ds4d_env`` is the underlying
:class:`ds4d.Env` (``get_state``, ``set_state``, ``env_args``, ...).
"""

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

import ds4d

#: The low-dim keys of ``agent_pos``, in order (3 + 4 + 2 values).
AGENT_POS_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")

OBS_TYPES = ("state", "pixels_agent_pos")

#: The camera ``render()`` shows.
RENDER_CAMERA = "agentview"


def env_id(task: str) -> str:
    """The gymnasium id of a built-in task (``lift`` -> ``ds4d/Lift-v0``)."""
    return f"ds4d/{ds4d.robosuite_env_name(task)}-v0"


class Ds4dEnv(gymnasium.Env[dict[str, Any], np.ndarray]):
    """One ds4d task as a gymnasium environment (the module's docstring has the details).

    ``task``: a built-in task (``ds4d.builtin_tasks()``) or a task file's path.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str,
        obs_type: str = "state",
        cameras: Sequence[str] = ds4d.DATASET_CAMERAS,
        camera_size: tuple[int, int] = (84, 84),
        reward_shaping: bool = False,
        render_mode: str | None = "rgb_array",
        render_size: tuple[int, int] = (256, 256),
        horizon: int | None = None,
        gripper_action: str = "target",
    ) -> None:
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        cameras = tuple(cameras) if obs_type == "pixels_agent_pos" else ()
        if obs_type == "pixels_agent_pos" and not cameras:
            raise ValueError("obs_type='pixels_agent_pos' needs at least one camera")
        self._env = ds4d.Env(
            task,
            cameras=cameras,
            camera_size=tuple(camera_size),
            reward_shaping=reward_shaping,
            horizon=horizon,
            gripper_action=gripper_action,
        )
        self.obs_type = obs_type
        self.cameras = cameras
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.task_description = self._env.description or self._env.task
        self.metadata = {**self.metadata, "task_description": self.task_description}
        self.action_space = spaces.Box(-1.0, 1.0, (self._env.action_dim,), np.float32)
        raw = self._env.observation()
        self._low_dim_keys = [k for k in self._env.observation_keys() if not k.endswith("_image")]
        self._last_obs = self._convert(raw)
        self.observation_space = spaces.Dict(
            {key: _space(value) for key, value in self._last_obs.items()}
        )

    @property
    def ds4d_env(self) -> ds4d.Env:
        """The underlying :class:`ds4d.Env`."""
        return self._env

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Starts episode ``seed``, or without one an episode drawn from ``np_random``."""
        super().reset(seed=seed)
        episode = seed if seed is not None else int(self.np_random.integers(2**63))
        self._last_obs = self._convert(self._env.reset(seed=episode))
        return self._last_obs, {"seed": episode, "is_success": self._env.is_success()}

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """One control step (20 Hz); see the module's docstring for what each value means."""
        action = np.asarray(action, dtype=np.float64)
        try:
            raw, reward, done, info = self._env.step(action)
        except ds4d.SimulationDiverged:
            info = {
                "success": False,
                "success_held": False,
                "horizon_reached": False,
                "steps": self._env.steps,
                "seed": self._env.seed,
                "is_success": False,
                "diverged": True,
            }
            return self._last_obs, 0.0, False, True, info
        info["is_success"] = bool(info["success"])
        info["diverged"] = False
        self._last_obs = self._convert(raw)
        return self._last_obs, float(reward), bool(info["success_held"]), bool(done), info

    def render(self) -> np.ndarray | None:
        """The ``agentview`` camera at ``render_size`` with ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            return None
        height, width = self.render_size
        return self._env.render(RENDER_CAMERA, height=height, width=width)

    def _convert(self, raw: dict[str, np.ndarray]) -> dict[str, Any]:
        """ds4d's observation dict as this env's observation."""
        if self.obs_type == "state":
            return {key: raw[key] for key in self._low_dim_keys}
        return {
            "pixels": {camera: raw[f"{camera}_image"] for camera in self.cameras},
            "agent_pos": np.concatenate([raw[key] for key in AGENT_POS_KEYS]),
        }


def _space(value: np.ndarray | dict[str, np.ndarray]) -> spaces.Space:
    """The space of one observation entry: images are uint8 (H, W, 3), the rest float64."""
    if isinstance(value, dict):
        return spaces.Dict({key: _space(image) for key, image in value.items()})
    if value.dtype == np.uint8:
        return spaces.Box(0, 255, value.shape, np.uint8)
    return spaces.Box(-np.inf, np.inf, value.shape, np.float64)


def register_envs() -> None:
    """Registers ``ds4d/<Task>-v0`` for every built-in task; ids already registered are left
    as they are, so calling it again (or importing this module) is harmless."""
    for task in ds4d.builtin_tasks():
        name = env_id(task)
        if name in gymnasium.registry:
            continue
        gymnasium.register(
            id=name,
            entry_point="ds4d.gym:Ds4dEnv",
            max_episode_steps=ds4d.Env(task).horizon,
            kwargs={"task": task},
        )


register_envs()
