"""robomimic 0.3 in ds4d: ``EnvDS4D`` (robomimic's ``EnvBase`` over ``ds4d.Env``) and
``register()``, which makes robomimic build ``EnvDS4D`` for ds4d datasets and checkpoints.

robomimic 0.3 has no environment registry: ``robomimic.utils.env_utils`` picks the class from
the env_meta's ``type``, and ds4d's datasets are robosuite-typed (``type`` 1, robosuite's
observation and action conventions). ``register()`` therefore replaces three functions of that
module, and each hands everything that is not ds4d's to the original:

- ``get_env_class``: ``EnvDS4D`` for an env_meta whose ``env_version`` starts with ``ds4d-``
  (and for an ``EnvDS4D`` instance);
- ``create_env_from_metadata`` (training rollouts, ``env_from_checkpoint``, playback) and
  ``create_env_for_data_processing`` (``dataset_states_to_obs``): an ``EnvDS4D`` for such an
  env_meta, since robomimic's own versions look the class up by ``type`` alone.

Launchers: ``python -m ds4d.robomimic.train`` (robomimic's ``scripts/train.py``) and
``python -m ds4d.robomimic.eval`` (as ``scripts/run_trained_agent.py``).
"""

from __future__ import annotations

from typing import Any

from ds4d.robomimic.env import DEFAULT_EVAL_SEED, EnvDS4D

__all__ = ["DEFAULT_EVAL_SEED", "EnvDS4D", "is_ds4d_env_meta", "register", "unregister"]

_ORIGINALS: dict[str, Any] = {}


def is_ds4d_env_meta(env_meta: Any) -> bool:
    """An env_meta (a dataset's ``env_args``, a checkpoint's ``env_metadata``) written by ds4d."""
    return isinstance(env_meta, dict) and str(env_meta.get("env_version", "")).startswith("ds4d-")


def register() -> None:
    """Routes ds4d env_metas to ``EnvDS4D`` in ``robomimic.utils.env_utils``; idempotent."""
    import robomimic.utils.env_utils as EnvUtils

    if _ORIGINALS:
        return
    get_env_class = EnvUtils.get_env_class
    create_env_from_metadata = EnvUtils.create_env_from_metadata
    create_env_for_data_processing = EnvUtils.create_env_for_data_processing
    _ORIGINALS.update(
        get_env_class=get_env_class,
        create_env_from_metadata=create_env_from_metadata,
        create_env_for_data_processing=create_env_for_data_processing,
    )

    def ds4d_get_env_class(env_meta=None, env_type=None, env=None):
        if is_ds4d_env_meta(env_meta) or isinstance(env, EnvDS4D):
            return EnvDS4D
        return get_env_class(env_meta=env_meta, env_type=env_type, env=env)

    def ds4d_create_env_from_metadata(
        env_meta, env_name=None, render=False, render_offscreen=False, use_image_obs=False
    ):
        if not is_ds4d_env_meta(env_meta):
            return create_env_from_metadata(
                env_meta,
                env_name=env_name,
                render=render,
                render_offscreen=render_offscreen,
                use_image_obs=use_image_obs,
            )
        env = EnvDS4D(
            env_name=env_name or env_meta["env_name"],
            render=render,
            render_offscreen=render_offscreen,
            use_image_obs=use_image_obs,
            postprocess_visual_obs=True,
            **env_meta["env_kwargs"],
        )
        print(f"Created ds4d environment {env!r} ({env.version})")
        print(f"Action size is {env.action_dimension}")
        EnvUtils.check_env_version(env, env_meta)
        return env

    def ds4d_create_env_for_data_processing(
        env_meta, camera_names, camera_height, camera_width, reward_shaping
    ):
        if not is_ds4d_env_meta(env_meta):
            return create_env_for_data_processing(
                env_meta, camera_names, camera_height, camera_width, reward_shaping
            )
        kwargs = dict(env_meta["env_kwargs"])
        for key in ("env_name", "camera_names", "camera_height", "camera_width", "reward_shaping"):
            kwargs.pop(key, None)
        env = EnvDS4D.create_for_data_processing(
            env_name=env_meta["env_name"],
            camera_names=camera_names,
            camera_height=camera_height,
            camera_width=camera_width,
            reward_shaping=reward_shaping,
            **kwargs,
        )
        EnvUtils.check_env_version(env, env_meta)
        return env

    EnvUtils.get_env_class = ds4d_get_env_class
    EnvUtils.create_env_from_metadata = ds4d_create_env_from_metadata
    EnvUtils.create_env_for_data_processing = ds4d_create_env_for_data_processing


def unregister() -> None:
    """Puts robomimic's own functions back."""
    import robomimic.utils.env_utils as EnvUtils

    for name, function in _ORIGINALS.items():
        setattr(EnvUtils, name, function)
    _ORIGINALS.clear()
