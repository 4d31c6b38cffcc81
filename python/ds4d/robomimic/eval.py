"""Evaluate a robomimic checkpoint in ds4d, as robomimic's ``scripts/run_trained_agent.py`` does:

    python -m ds4d.robomimic.eval --agent CKPT.pth --n 50 [--horizon H] [--seed S]
        [--batch N] [--video_path OUT.mp4] [--camera_names agentview] [--json OUT.json]

The policy and the environment come from the checkpoint (``policy_from_checkpoint``, its
``env_metadata``); each episode runs through robomimic's own ``rollout``, or with ``--batch N``
(N > 1, no video) ``N`` episodes at a time through ``ds4d.robomimic.rollouts`` (the same
episodes, ending at the first success as robomimic's ``rollout`` does; an image policy's
calls served together, 2.4-54x faster on a CPU). Episodes start at seed
``--seed`` (default 1,000,000: not the seeds ds4d's datasets were recorded at) and take the
following seeds in turn, so a run is reproducible.
"""

from __future__ import annotations

import argparse
import json
import sys
from copy import deepcopy
from typing import Any

import numpy as np

from ds4d.robomimic import DEFAULT_EVAL_SEED, is_ds4d_env_meta, register
from ds4d.robomimic.rollouts import batchable, run_rollouts


def load_checkpoint(path: str) -> dict[str, Any]:
    """A robomimic checkpoint's dict. torch 2.6 and later load with ``weights_only=True``; a
    robomimic 0.3 checkpoint also holds numpy arrays (normalisation statistics), which are
    allowed here by name (no other pickled code is run)."""
    import torch

    safe = [np.ndarray, np.dtype, np.core.multiarray._reconstruct]
    safe += [type(np.dtype(t)) for t in ("float32", "float64", "int64", "uint8", "bool")]
    with torch.serialization.safe_globals(safe):
        return torch.load(path, map_location="cpu", weights_only=True)


def evaluate(
    agent: str,
    n: int,
    horizon: int | None = None,
    seed: int = DEFAULT_EVAL_SEED,
    video_path: str | None = None,
    camera_names: tuple[str, ...] = ("agentview",),
    video_skip: int = 5,
    batch: int = 1,
) -> dict[str, Any]:
    """Rolls a checkpoint's policy out for ``n`` episodes (``batch`` at a time without a
    video); robomimic's per-episode stats and their means (``Success_Rate``, ``Return``,
    ``Horizon``), ``Num_Success`` and the env."""
    import imageio
    import robomimic.utils.env_utils as EnvUtils
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.torch_utils as TorchUtils
    import torch
    from robomimic.scripts.run_trained_agent import rollout

    register()
    ckpt_dict = load_checkpoint(agent)
    device = TorchUtils.get_torch_device(try_to_use_cuda=True)
    policy, ckpt_dict = FileUtils.policy_from_checkpoint(ckpt_dict=ckpt_dict, device=device)
    if horizon is None:
        config, _ = FileUtils.config_from_checkpoint(ckpt_dict=ckpt_dict)
        horizon = config.experiment.rollout.horizon
    env_meta = deepcopy(ckpt_dict["env_metadata"])
    if is_ds4d_env_meta(env_meta):
        env_meta["env_kwargs"]["seed"] = seed
    env = EnvUtils.create_env_from_metadata(
        env_meta=env_meta,
        render=False,
        render_offscreen=video_path is not None,
        use_image_obs=ckpt_dict["shape_metadata"]["use_images"],
    )
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    writer = imageio.get_writer(video_path, fps=20) if video_path else None
    batched = batch > 1 and writer is None and batchable(policy, {"env": env})
    keys = ("Success_Rate", "Return", "Horizon")
    episodes = []
    try:
        if batched:
            for episode in run_rollouts(policy, env, horizon, n, True, batch_size=batch):
                episodes.append({k: float(episode[k]) for k in keys})
        else:
            for _ in range(n):
                stats, _traj = rollout(
                    policy=policy,
                    env=env,
                    horizon=horizon,
                    video_writer=writer,
                    video_skip=video_skip,
                    camera_names=list(camera_names),
                )
                episodes.append({k: float(v) for k, v in stats.items()})
    finally:
        if writer is not None:
            writer.close()
    summary: dict[str, Any] = {k: float(np.mean([e[k] for e in episodes])) for k in keys}
    summary["Num_Success"] = int(sum(e["Success_Rate"] for e in episodes))
    summary["n"] = n
    summary["batch"] = batch if batched else 1
    summary["first_seed"] = seed
    summary["horizon"] = horizon
    summary["env"] = repr(env)
    summary["env_version"] = env.version
    summary["episodes"] = episodes
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ds4d.robomimic.eval", description=__doc__)
    parser.add_argument("--agent", required=True, help="robomimic checkpoint (.pth)")
    parser.add_argument("--n", type=int, default=50, help="episodes (default 50)")
    parser.add_argument("--horizon", type=int, help="steps per episode (default: the config's)")
    parser.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED, help="first episode seed")
    parser.add_argument("--video_path", help="write the rollouts to this video")
    parser.add_argument("--video_skip", type=int, default=5, help="frames between video frames")
    parser.add_argument("--camera_names", nargs="+", default=["agentview"], help="video cameras")
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument(
        "--batch",
        type=int,
        default=1,
        help="episodes a policy call serves (default 1: robomimic's rollout; not with a video)",
    )
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error("--n must be at least 1")
    if args.batch < 1:
        parser.error("--batch must be at least 1")
    if args.batch > 1 and args.video_path:
        parser.error("--batch runs episodes side by side: a video needs --batch 1")
    summary = evaluate(
        args.agent,
        args.n,
        horizon=args.horizon,
        seed=args.seed,
        video_path=args.video_path,
        camera_names=tuple(args.camera_names),
        video_skip=args.video_skip,
        batch=args.batch,
    )
    shown = {k: v for k, v in summary.items() if k != "episodes"}
    print("Average Rollout Stats")
    print(json.dumps(shown, indent=4))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
