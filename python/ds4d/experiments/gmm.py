"""What a robomimic GMM policy's mixture head does at a grasp, read on a dataset's own states.

``python -m ds4d.experiments gmm CHECKPOINT --dataset H5 [--json]`` loads a BC or BC-RNN
checkpoint with a GMM head (robomimic's ``GMMActorNetwork`` / ``RNNGMMActorNetwork``), runs it
in training mode over the dataset's states (the learned scales, not the evaluation's low-noise
ones; BC-RNN in chunks of its ``rnn.horizon`` from a zero state, as its rollouts reset it) and
reports, at two kinds of grasp state, the mixture weight of the modes whose gripper mean closes
(> 0) against what the data does there:

- hover: the fingers open (wider than ``open_width_m``) and the gripper 5-10 cm above the
  object's origin (``robot0_eef_pos`` against ``object[:3]``): the data opens (-1) there;
- holding: the fingers closed on something (narrower than ``open_width_m``) while the data's
  gripper action closes (+1).

A policy whose closing weight at hover states is high closes too early; one whose weight at
holding states is low lets go. It reads any robomimic low-dim dataset with those keys (ds4d's
Lift, or robosuite's recorded in robomimic's layout), so the same numbers compare learners on
ds4d's and on robosuite's data (``docs/table2.md``, stop 32).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

#: Fingers wider than this are open (Lift's cube is 4 cm: closed on it the fingers are ~4 cm).
OPEN_WIDTH_M = 0.06
#: The gripper's height over the object's origin at a hover state.
HOVER_ABOVE_M = (0.05, 0.10)
REQUIRED_KEYS = ("robot0_eef_pos", "robot0_gripper_qpos", "object")


class GmmProbeError(ValueError):
    """A checkpoint or dataset this probe cannot read (the message says which and why)."""


def _load_states(dataset: Path, obs_keys: list[str], filter_key: str | None):
    import h5py

    if not dataset.is_file():
        raise GmmProbeError(f"{dataset}: no such dataset")
    with h5py.File(dataset, "r") as f:
        if "data" not in f:
            raise GmmProbeError(f"{dataset}: not a robomimic dataset (no data group)")
        if filter_key is None:
            demos = sorted(f["data"], key=lambda d: int(d.split("_")[-1]))
        else:
            if f"mask/{filter_key}" not in f:
                raise GmmProbeError(f"{dataset}: no mask/{filter_key}")
            demos = [d.decode() for d in f[f"mask/{filter_key}"][:]]
        if not demos:
            raise GmmProbeError(f"{dataset}: no demonstrations")
        first = f[f"data/{demos[0]}/obs"]
        missing = [k for k in sorted(set(obs_keys) | set(REQUIRED_KEYS)) if k not in first]
        if missing:
            raise GmmProbeError(f"{dataset}: observations lack {', '.join(missing)}")
        # each key read once: the policy's inputs and the keys that classify the states
        columns: dict[str, list[np.ndarray]] = {
            k: [] for k in sorted(set(obs_keys) | set(REQUIRED_KEYS))
        }
        grip, lengths = [], []
        for d in demos:
            o = f[f"data/{d}/obs"]
            for k, parts in columns.items():
                parts.append(o[k][:])
            grip.append(f[f"data/{d}/actions"][:, -1])
            lengths.append(len(grip[-1]))
    arrays = {k: np.concatenate(v) for k, v in columns.items()}
    grip = np.concatenate(grip)
    width_m = arrays["robot0_gripper_qpos"][:, 0] - arrays["robot0_gripper_qpos"][:, 1]
    above_m = arrays["robot0_eef_pos"][:, 2] - arrays["object"][:, 2]
    hover = (width_m > OPEN_WIDTH_M) & (above_m > HOVER_ABOVE_M[0]) & (above_m < HOVER_ABOVE_M[1])
    holding = (width_m < OPEN_WIDTH_M) & (grip > 0)
    obs = {k: arrays[k].astype(np.float32) for k in obs_keys}
    return obs, lengths, grip, hover, holding


def _mixture(net, obs: dict[str, np.ndarray], lengths: list[int], horizon: int | None):
    """Mixture weights, gripper means and gripper scales at every state: (N, K), (N, K), (N, K)."""
    import torch

    def parts(dist):
        w = dist.mixture_distribution.probs
        base = dist.component_distribution.base_dist
        return w, base.loc[..., -1], base.scale[..., -1]

    with torch.no_grad():
        if horizon is None:
            batch = {k: torch.from_numpy(v) for k, v in obs.items()}
            w, mu, sigma = parts(net.forward_train(obs_dict=batch))
            return w.numpy(), mu.numpy(), sigma.numpy()
        # chunks of the rollout's horizon from a zero state, grouped by length for batching
        chunks: dict[int, list[int]] = {}
        start = 0
        for n in lengths:
            for s in range(start, start + n, horizon):
                chunks.setdefault(min(horizon, start + n - s), []).append(s)
            start += n
        out_w = out_mu = out_sigma = None
        for length, starts in chunks.items():
            index = np.asarray(starts)[:, None] + np.arange(length)[None, :]
            batch = {k: torch.from_numpy(v[index]) for k, v in obs.items()}
            w, mu, sigma = (x.numpy() for x in parts(net.forward_train(obs_dict=batch)))
            if out_w is None:
                total, k = sum(lengths), w.shape[-1]
                out_w, out_mu, out_sigma = (np.zeros((total, k), np.float32) for _ in range(3))
            out_w[index], out_mu[index], out_sigma[index] = w, mu, sigma
        return out_w, out_mu, out_sigma


def mixture_at_grasp(
    checkpoint: str | Path, dataset: str | Path, filter_key: str | None = None
) -> dict[str, Any]:
    """The closing modes' weight at hover and holding states (module doc), per mode too."""
    import robomimic.utils.file_utils as FileUtils
    import torch
    from robomimic.models.policy_nets import GMMActorNetwork, RNNGMMActorNetwork

    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise GmmProbeError(f"{checkpoint}: no such checkpoint")
    try:
        policy, ckpt = FileUtils.policy_from_checkpoint(
            ckpt_path=str(checkpoint), device=torch.device("cpu")
        )
    except Exception as error:  # robomimic raises bare exceptions on a bad file
        raise GmmProbeError(f"{checkpoint}: not a robomimic checkpoint ({error})") from error
    algo = policy.policy
    net = algo.nets["policy"] if "policy" in algo.nets else None
    if not isinstance(net, (GMMActorNetwork, RNNGMMActorNetwork)):
        raise GmmProbeError(
            f"{checkpoint}: the policy ({ckpt.get('algo_name')}) has no GMM head "
            f"(algo.gmm.enabled is false, or the algorithm has none)"
        )
    horizon = int(algo.algo_config.rnn.horizon) if isinstance(net, RNNGMMActorNetwork) else None
    obs, lengths, grip, hover, holding = _load_states(
        Path(dataset), list(algo.obs_key_shapes), filter_key
    )
    net.train(True)
    w, mu, sigma = _mixture(net, obs, lengths, horizon)
    closing = (w * (mu > 0)).sum(axis=1)
    epoch = re.search(r"model_epoch_(\d+)", checkpoint.name)

    def summary(mask: np.ndarray) -> dict[str, Any]:
        if not mask.any():
            return {"states": 0}
        p = closing[mask]
        return {
            "states": int(mask.sum()),
            "closing_weight_mean": float(p.mean()),
            "closing_weight_median": float(np.median(p)),
            "data_closing_fraction": float(np.mean(grip[mask] > 0)),
            "modes": [
                {
                    "weight": float(w[mask, j].mean()),
                    "gripper_mean": float(np.median(mu[mask, j])),
                    "gripper_scale": float(np.median(sigma[mask, j])),
                }
                for j in range(w.shape[1])
            ],
        }

    return {
        "checkpoint": str(checkpoint),
        "epoch": int(epoch.group(1)) if epoch else None,
        "algo": ckpt.get("algo_name"),
        "rnn_horizon": horizon,
        "dataset": str(dataset),
        "states": int(sum(lengths)),
        "hover": summary(hover),
        "holding": summary(holding),
    }


def format_report(result: dict[str, Any]) -> str:
    lines = [
        f"{result['checkpoint']} ({result['algo']}, epoch {result['epoch']}) on "
        f"{result['dataset']} ({result['states']} states)",
    ]
    for name, data_says in (("hover", "opens"), ("holding", "closes")):
        s = result[name]
        if not s["states"]:
            lines.append(f"{name}: no such states")
            continue
        lines.append(
            f"{name}: {s['states']} states (the data {data_says}: closing fraction "
            f"{s['data_closing_fraction']:.2f}); closing modes' weight mean "
            f"{s['closing_weight_mean']:.3f}, median {s['closing_weight_median']:.3f}"
        )
        for j, m in enumerate(s["modes"]):
            lines.append(
                f"  mode {j}: weight {m['weight']:.3f}, gripper mean {m['gripper_mean']:+.3f} "
                f"scale {m['gripper_scale']:.4f}"
            )
    return "\n".join(lines)
