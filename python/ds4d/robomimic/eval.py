"""Evaluate a robomimic checkpoint in ds4d, as robomimic's ``scripts/run_trained_agent.py`` does:

    python -m ds4d.robomimic.eval --agent CKPT.pth --n 50 [--horizon H] [--seed S]
        [--batch N] [--video_path OUT.mp4] [--camera_names agentview] [--json OUT.json]
        [--dataset_path OUT.hdf5 [--dataset_obs]]

The policy and the environment come from the checkpoint (``policy_from_checkpoint``, its
``env_metadata``); each episode runs through robomimic's own ``rollout``, or with ``--batch N``
(N > 1, no video) ``N`` episodes at a time through ``ds4d.robomimic.rollouts`` (the same
episodes, ending at the first success as robomimic's ``rollout`` does; an image policy's
calls served together, 2.4-54x faster on a CPU). Episodes start at seed
``--seed`` (default 1,000,000: not the seeds ds4d's datasets were recorded at) and take the
following seeds in turn, so a run is reproducible.

``--dataset_path`` writes the rollouts as robomimic's script does (``data/demo_N`` with
``actions``, ``rewards``, ``dones``, ``states``: the simulator state before each step, and with
``--dataset_obs`` the observations ``obs`` / ``next_obs``; ``num_samples`` per demo, ``total`` and
``env_args`` on ``data``), plus each demo's episode ``seed`` (ds4d's datasets carry it, and
``reset_to`` rebuilds the episode from it), batched or not. The file appears complete or not at
all: it is written as ``OUT.hdf5.part`` and renamed when the last episode is in; a run that
fails leaves the ``.part`` file with the episodes finished before the failure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from copy import deepcopy
from typing import Any

import numpy as np

from ds4d.robomimic import DEFAULT_EVAL_SEED, is_ds4d_env_meta, register
from ds4d.robomimic.rollouts import batchable, run_rollouts, unprocessing_copies


def load_checkpoint(path: str) -> dict[str, Any]:
    """A robomimic checkpoint's dict. torch 2.6 and later load with ``weights_only=True``; a
    robomimic 0.3 checkpoint also holds numpy arrays (normalisation statistics), which are
    allowed here by name (no other pickled code is run)."""
    import torch

    safe = [np.ndarray, np.dtype, np.core.multiarray._reconstruct]
    safe += [type(np.dtype(t)) for t in ("float32", "float64", "int64", "uint8", "bool")]
    with torch.serialization.safe_globals(safe):
        return torch.load(path, map_location="cpu", weights_only=True)


class RolloutWriter:
    """Rollouts to an HDF5 file in the layout of robomimic's ``run_trained_agent.py``, one demo
    group per finished episode; :meth:`close` finishes the file and moves it into place."""

    def __init__(self, path: str, with_obs: bool) -> None:
        import h5py

        self.path = os.fspath(path)
        self.part = self.path + ".part"
        self.with_obs = with_obs
        self.file = h5py.File(self.part, "w")
        self.data = self.file.create_group("data")
        self.count = 0
        self.total = 0

    def write(self, trajectory: dict[str, Any]) -> None:
        group = self.data.create_group(f"demo_{self.count}")
        for key in ("actions", "states", "rewards", "dones"):
            group.create_dataset(key, data=np.asarray(trajectory[key]))
        if self.with_obs:
            for part in ("obs", "next_obs"):
                for key, value in trajectory[part].items():
                    group.create_dataset(f"{part}/{key}", data=np.asarray(value))
        initial = trajectory["initial_state_dict"]
        if "model" in initial:
            group.attrs["model_file"] = initial["model"]
        if "seed" in initial:
            group.attrs["seed"] = int(initial["seed"])
        samples = int(np.asarray(trajectory["actions"]).shape[0])
        group.attrs["num_samples"] = samples
        self.total += samples
        self.count += 1
        self.file.flush()

    def close(self, env_args: dict[str, Any]) -> None:
        self.data.attrs["total"] = self.total
        self.data.attrs["env_args"] = json.dumps(env_args, indent=4)
        self.file.close()
        os.replace(self.part, self.path)

    def abandon(self) -> None:
        """Closes the file where it is (``.part``), keeping the episodes written so far."""
        if self.file.id.valid:
            self.file.close()


def evaluate(
    agent: str,
    n: int,
    horizon: int | None = None,
    seed: int = DEFAULT_EVAL_SEED,
    video_path: str | None = None,
    camera_names: tuple[str, ...] = ("agentview",),
    video_skip: int = 5,
    batch: int = 1,
    dataset_path: str | None = None,
    dataset_obs: bool = False,
) -> dict[str, Any]:
    """Rolls a checkpoint's policy out for ``n`` episodes (``batch`` at a time without a
    video); robomimic's per-episode stats and their means (``Success_Rate``, ``Return``,
    ``Horizon``), ``Num_Success`` and the env. With ``dataset_path`` the trajectories are
    written there (:class:`RolloutWriter`; with ``dataset_obs``, their observations too)."""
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
    recorder = RolloutWriter(dataset_path, dataset_obs) if dataset_path else None
    record = recorder.write if recorder is not None else None
    try:
        with unprocessing_copies():
            if batched:
                for episode in run_rollouts(
                    policy, env, horizon, n, True, batch, record=record, record_obs=dataset_obs
                ):
                    episodes.append({k: float(episode[k]) for k in keys})
            else:
                for _ in range(n):
                    stats, traj = rollout(
                        policy=policy,
                        env=env,
                        horizon=horizon,
                        video_writer=writer,
                        video_skip=video_skip,
                        return_obs=dataset_obs,
                        camera_names=list(camera_names),
                    )
                    episodes.append({k: float(v) for k, v in stats.items()})
                    if record is not None:
                        record(traj)
        if recorder is not None:
            recorder.close(env.serialize())
    finally:
        if writer is not None:
            writer.close()
        if recorder is not None:
            recorder.abandon()
    summary: dict[str, Any] = {k: float(np.mean([e[k] for e in episodes])) for k in keys}
    summary["Num_Success"] = int(sum(e["Success_Rate"] for e in episodes))
    summary["n"] = n
    summary["batch"] = batch if batched else 1
    summary["first_seed"] = seed
    summary["horizon"] = horizon
    summary["env"] = repr(env)
    summary["env_version"] = env.version
    summary["episodes"] = episodes
    if dataset_path:
        summary["dataset_path"] = os.fspath(dataset_path)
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
    parser.add_argument("--dataset_path", help="write the rollouts to this HDF5 file")
    parser.add_argument(
        "--dataset_obs", action="store_true", help="with --dataset_path: the observations too"
    )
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
    if args.dataset_obs and not args.dataset_path:
        parser.error("--dataset_obs needs --dataset_path")
    if args.dataset_path:
        folder = os.path.dirname(os.path.abspath(args.dataset_path))
        if not os.path.isdir(folder):
            parser.error(f"--dataset_path: the folder {folder} does not exist")
        if os.path.isdir(args.dataset_path):
            parser.error(f"--dataset_path: {args.dataset_path} is a folder, not a file")
    try:
        summary = evaluate(
            args.agent,
            args.n,
            horizon=args.horizon,
            seed=args.seed,
            video_path=args.video_path,
            camera_names=tuple(args.camera_names),
            video_skip=args.video_skip,
            batch=args.batch,
            dataset_path=args.dataset_path,
            dataset_obs=args.dataset_obs,
        )
    except OSError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    shown = {k: v for k, v in summary.items() if k != "episodes"}
    print("Average Rollout Stats")
    print(json.dumps(shown, indent=4))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
