"""Evaluation rollouts of robomimic image policies in ds4d: robomimic 0.3.0's own
``TrainUtils.rollout_with_stats`` (one episode after another, one observation a policy call)
against ``ds4d.robomimic.rollouts`` (``--batch`` episodes a call), measured side by side.

The policies are robomimic's BC and BC-RNN (and with ``--policies``, BCQ) with the robomimic
paper's image settings (``generate_paper_configs``: ResNet-18 encoders with spatial softmax,
both 84x84 cameras, BC-RNN's 1000-unit LSTM, BCQ's 100 sampled actions a step), untrained:
they never succeed, so every episode runs the whole horizon, as in a short-budget image cell.
Both sides run the same episode seeds from a fresh env each; the samples alternate (one by
one, then batched), and the speedup is the median of the per-pair ratios. Run as
``python -m ds4d.bench --rollouts``.
"""

from __future__ import annotations

import contextlib
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

LOW_DIM = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"]
RGB = ["agentview_image", "robot0_eye_in_hand_image"]


def untrained_policy(config, dataset: Path, seed: int = 0):
    """A ``RolloutPolicy`` of ``config``'s algorithm for ``dataset``'s observation and action
    shapes, its weights initialised from ``seed`` and in eval mode (the tests' policies too)."""
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils
    import torch
    from robomimic.algo import RolloutPolicy, algo_factory

    ObsUtils.initialize_obs_utils_with_config(config)
    shapes = FileUtils.get_shape_metadata_from_dataset(
        dataset_path=str(dataset), all_obs_keys=config.all_obs_keys, verbose=False
    )
    torch.manual_seed(seed)
    model = algo_factory(
        algo_name=config.algo_name,
        config=config,
        obs_key_shapes=shapes["all_shapes"],
        ac_dim=shapes["ac_dim"],
        device=torch.device("cpu"),
    )
    model.set_eval()
    return RolloutPolicy(model)


def _policy(dataset: Path, algo: str):
    import robomimic.scripts.generate_paper_configs as paper
    from robomimic.config import config_factory

    config = config_factory("bcq" if algo == "bcq" else "bc")
    config = paper.modify_config_for_default_image_exp(config)
    modify = {
        "bc": paper.modify_bc_config_for_dataset,
        "bc_rnn": paper.modify_bc_rnn_config_for_dataset,
        "bcq": paper.modify_bcq_config_for_dataset,
    }[algo]
    config = modify(config, task_name="lift", dataset_type="ph", hdf5_type="image")
    with config.values_unlocked():
        config.train.cuda = False
    return untrained_policy(config, dataset)


def _env(dataset: Path):
    import robomimic.utils.file_utils as FileUtils

    from ds4d.robomimic import EnvDS4D

    env_meta = FileUtils.get_env_metadata_from_dataset(dataset_path=str(dataset))
    return EnvDS4D(env_meta["env_name"], use_image_obs=True, **env_meta["env_kwargs"])


#: The policies measured by default; BCQ (``--policies bc,bc_rnn,bcq``) takes robomimic's loop
#: about 3.8 s a step here (each image encoded once per sampled action, 100 times).
POLICIES = ("bc", "bc_rnn")


def run(
    binary: Path,
    episodes: int,
    horizon: int,
    batch: int,
    samples: int,
    policies: tuple[str, ...] = POLICIES,
) -> dict[str, Any]:
    """The measurements; robomimic's own printing goes to stderr (stdout is the report's)."""
    with contextlib.redirect_stdout(sys.stderr):
        return _run(binary, episodes, horizon, batch, samples, policies)


def _run(
    binary: Path, episodes: int, horizon: int, batch: int, samples: int, policies: tuple[str, ...]
) -> dict[str, Any]:
    import robomimic.utils.train_utils as TrainUtils
    import torch

    from ds4d.robomimic.rollouts import rollout_with_stats

    torch.set_num_threads(1)
    results: dict[str, Any] = {
        "episodes": episodes,
        "horizon": horizon,
        "batch": batch,
        "samples": samples,
        "torch_threads": 1,
        "policies": {},
    }
    with tempfile.TemporaryDirectory(prefix="ds4d-bench-rollouts-") as tmp:
        dataset = Path(tmp) / "lift.hdf5"
        subprocess.run(
            [str(binary), "record", "--task", "lift", "--policy", "scripted", "--images"]
            + ["--episodes", "1", "--seed", "0", "--out", str(dataset)],
            check=True,
            capture_output=True,
        )
        for algo in policies:
            policy = _policy(dataset, algo)
            one_env, batched_env = _env(dataset), _env(dataset)
            # the batch's env copies are made before the first timed sample
            rollout_with_stats(
                policy, {"Lift": batched_env}, horizon=1, num_episodes=batch, batch_size=batch
            )
            one_s, batched_s = [], []
            for _ in range(samples):
                for env in (one_env, batched_env):
                    env.env.next_seed = 1_000_000
                started = time.perf_counter()
                TrainUtils.rollout_with_stats(
                    policy, {"Lift": one_env}, horizon=horizon, num_episodes=episodes
                )
                one_s.append(time.perf_counter() - started)
                started = time.perf_counter()
                rollout_with_stats(
                    policy,
                    {"Lift": batched_env},
                    horizon=horizon,
                    num_episodes=episodes,
                    batch_size=batch,
                )
                batched_s.append(time.perf_counter() - started)
            steps = episodes * horizon
            results["policies"][algo] = {
                "robomimic_ms_per_step": 1e3 * statistics.median(one_s) / steps,
                "batched_ms_per_step": 1e3 * statistics.median(batched_s) / steps,
                "speedup": statistics.median(a / b for a, b in zip(one_s, batched_s, strict=True)),
                "robomimic_s": one_s,
                "batched_s": batched_s,
            }
    return results


def to_text(r: dict[str, Any]) -> str:
    lines = [
        f"ds4d.bench --rollouts: untrained robomimic image policies (paper settings, two 84x84 "
        f"cameras), {r['episodes']} episodes of {r['horizon']} steps, one torch thread, medians "
        f"of {r['samples']} alternating samples"
    ]
    for algo, p in r["policies"].items():
        lines.append(
            f"{algo:7s} robomimic one by one {p['robomimic_ms_per_step']:.1f} ms/step, ds4d "
            f"{r['batch']} at a time {p['batched_ms_per_step']:.1f} ms/step: "
            f"{p['speedup']:.2f}x"
        )
    return "\n".join(lines) + "\n"
