"""``EnvDS4D``: robomimic 0.3's environment contract (``robomimic.envs.env_base.EnvBase``) over
``ds4d.Env``, so robomimic's training rollouts, ``run_trained_agent`` and its data-processing
scripts run in ds4d's simulator. It follows robomimic's own robosuite wrapper
(``EnvRobosuite``) wherever ds4d's datasets match robosuite's (they carry ``type`` 1 and
robosuite's ``env_kwargs``), and differs where the simulator does:

- images are already top to bottom (robosuite's are flipped and robomimic flips them back);
- the simulator state is a flat vector without a model XML; an episode's object sizes come
  from its seed, so ``get_state`` adds ``"seed"`` and ``reset_to`` uses it when present;
- there is no on-screen viewer (``ds4d gui`` is the operator window): ``render(mode="human")``
  raises; every reset without a state draws the next seed (deterministic, starting at
  ``seed``, 1,000,000 by default so evaluation episodes are not the datasets' seeds).
"""

from __future__ import annotations

from copy import deepcopy
from typing import Any

import numpy as np
import robomimic.envs.env_base as EB
import robomimic.utils.obs_utils as ObsUtils

import ds4d

#: The seed of the first evaluation episode (datasets recorded by ds4d start at low seeds).
DEFAULT_EVAL_SEED = 1_000_000

# robosuite keyword arguments that a ds4d dataset's env_kwargs carries and ds4d either reads
# below or fixes by construction (robosuite's renderer flags, the single Panda)
_ROBOSUITE_KWARGS = {
    "has_renderer",
    "has_offscreen_renderer",
    "ignore_done",
    "use_object_obs",
    "use_camera_obs",
    "control_freq",
    "horizon",
    "controller_configs",
    "robots",
    "camera_depths",
    "camera_heights",
    "camera_widths",
    "camera_names",
    "reward_shaping",
    "reward_scale",
    "render_gpu_device_id",
}
# ds4d's own: a task file path for tasks that are not built in, the first episode's seed
_DS4D_KWARGS = {"ds4d_task", "seed", "gripper_action"}


def _first(value: Any) -> int:
    """robosuite takes one camera size or one per camera; ds4d renders all at one size."""
    if isinstance(value, list | tuple):
        if len(set(value)) > 1:
            raise ValueError(f"ds4d renders every camera at one size, got {value}")
        value = value[0]
    return int(value)


class EnvDS4D(EB.EnvBase):
    """A ds4d task as a robomimic environment."""

    def __init__(
        self,
        env_name: str,
        render: bool = False,
        render_offscreen: bool = False,
        use_image_obs: bool = False,
        postprocess_visual_obs: bool = True,
        **kwargs: Any,
    ) -> None:
        unknown = set(kwargs) - _ROBOSUITE_KWARGS - _DS4D_KWARGS
        if unknown:
            raise ValueError(
                f"EnvDS4D: unknown env_kwargs {sorted(unknown)}; ds4d reads "
                f"{sorted(_ROBOSUITE_KWARGS | _DS4D_KWARGS)}"
            )
        controller = kwargs.get("controller_configs") or {}
        if controller and controller.get("type", "OSC_POSE") != "OSC_POSE":
            raise ValueError(
                f"EnvDS4D: ds4d's arm runs robosuite's OSC_POSE controller, the dataset asks for "
                f"{controller.get('type')!r}"
            )
        if int(kwargs.get("control_freq", 20)) != 20:
            raise ValueError(
                f"EnvDS4D: ds4d steps at 20 Hz, the dataset asks for {kwargs['control_freq']} Hz"
            )
        if render:
            raise ValueError(
                "EnvDS4D has no on-screen viewer: render with render_offscreen (videos) or "
                "open the operator window with `ds4d gui`"
            )
        self.postprocess_visual_obs = postprocess_visual_obs
        self._use_image_obs = use_image_obs
        #: copies for batched rollouts (``ds4d.robomimic.rollouts``), made once and kept
        self.rollout_copies: list[EnvDS4D] = []
        self._env_name = env_name
        self._init_kwargs = deepcopy(kwargs)
        cameras: list[str] = []
        if use_image_obs:
            names = kwargs.get("camera_names") or list(ds4d.DATASET_CAMERAS)
            cameras = [names] if isinstance(names, str) else list(names)
        size = (_first(kwargs.get("camera_heights", 84)), _first(kwargs.get("camera_widths", 84)))
        task = kwargs.get("ds4d_task") or ds4d.task_from_env_name(env_name)
        horizon = kwargs.get("horizon")
        self.env = ds4d.Env(
            task,
            seed=int(kwargs.get("seed", DEFAULT_EVAL_SEED)),
            cameras=tuple(cameras),
            camera_size=size,
            reward_shaping=bool(kwargs.get("reward_shaping", False)),
            horizon=int(horizon) if horizon is not None else None,
            gripper_action=str(kwargs.get("gripper_action", "target")),
        )

    def copy(self) -> EnvDS4D:
        """A new env of the same class, task and settings, with its own simulator."""
        return type(self)(
            self._env_name,
            use_image_obs=self._use_image_obs,
            postprocess_visual_obs=self.postprocess_visual_obs,
            **deepcopy(self._init_kwargs),
        )

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, dict]:
        obs, reward, _done, info = self.env.step(np.asarray(action, dtype=np.float64))
        return self.get_observation(obs), reward, self.is_done(), info

    def reset(self) -> dict:
        return self.get_observation(self.env.reset())

    def reset_to(self, state: dict) -> dict | None:
        """Restores ``state["states"]`` (a dataset row) exactly; with ``state["seed"]`` (the
        demo's ``seed`` attribute) the episode is rebuilt for that seed first (its object
        sizes). Returns the observation when a state was restored."""
        if "goal" in state:
            self.set_goal(**state["goal"])
        if "states" not in state:
            if "seed" in state:
                self.env.reset(seed=int(state["seed"]))
            return None
        seed = state.get("seed")
        obs = self.env.set_state(
            np.asarray(state["states"], dtype=np.float64),
            seed=int(seed) if seed is not None else None,
        )
        return self.get_observation(obs)

    def render(
        self,
        mode: str = "human",
        height: int | None = None,
        width: int | None = None,
        camera_name: str = "agentview",
    ) -> np.ndarray:
        if mode == "rgb_array":
            return self.env.render(camera_name, height=height or 512, width=width or 512)
        raise NotImplementedError(
            f"EnvDS4D.render(mode={mode!r}): only 'rgb_array'; the operator window is `ds4d gui`"
        )

    def get_observation(self, di: dict | None = None) -> dict:
        if di is None:
            di = self.env.observation()
        ret = {}
        for key, value in di.items():
            is_rgb = (
                key.endswith("_image")
                and key in ObsUtils.OBS_KEYS_TO_MODALITIES
                and ObsUtils.key_is_obs_modality(key=key, obs_modality="rgb")
            )
            if is_rgb and self.postprocess_visual_obs:
                ret[key] = ObsUtils.process_obs(obs=value, obs_key=key)
            else:
                ret[key] = value
        return ret

    def get_state(self) -> dict:
        return {"states": self.env.get_state(), "seed": self.env.seed}

    def get_reward(self) -> float:
        return self.env.reward()

    def get_goal(self) -> dict:
        raise NotImplementedError("ds4d tasks have no goal observations")

    def set_goal(self, **kwargs: Any) -> None:
        raise NotImplementedError("ds4d tasks have no goal observations")

    def is_done(self) -> bool:
        # as robosuite's: episodes run to the rollout horizon
        return False

    def is_success(self) -> dict:
        return {"task": self.env.is_success()}

    @property
    def action_dimension(self) -> int:
        return self.env.action_dim

    @property
    def name(self) -> str:
        return self._env_name

    @property
    def type(self) -> int:
        # ds4d's datasets are robosuite-typed (robosuite's observation and action conventions);
        # ds4d.robomimic.register() tells them apart by their env_version
        return EB.EnvType.ROBOSUITE_TYPE

    @property
    def version(self) -> str:
        return ds4d.env_version()

    def serialize(self) -> dict:
        return {
            "env_name": self.name,
            "env_version": self.version,
            "type": self.type,
            "env_kwargs": deepcopy(self._init_kwargs),
        }

    @classmethod
    def create_for_data_processing(
        cls,
        env_name: str,
        camera_names: list[str],
        camera_height: int,
        camera_width: int,
        reward_shaping: bool,
        **kwargs: Any,
    ) -> EnvDS4D:
        has_camera = len(camera_names) > 0
        kwargs = dict(kwargs)
        kwargs["reward_shaping"] = reward_shaping
        if has_camera:
            kwargs["camera_names"] = list(camera_names)
            kwargs["camera_heights"] = camera_height
            kwargs["camera_widths"] = camera_width
        ObsUtils.initialize_obs_utils_with_obs_specs(
            {"obs": {"low_dim": [], "rgb": [f"{c}_image" for c in camera_names]}}
        )
        return cls(
            env_name=env_name,
            render=False,
            render_offscreen=has_camera,
            use_image_obs=has_camera,
            postprocess_visual_obs=False,
            **kwargs,
        )

    @property
    def rollout_exceptions(self) -> tuple[type[BaseException], ...]:
        return (ds4d.SimulationDiverged,)

    def __repr__(self) -> str:
        return f"EnvDS4D({self.env!r})"
