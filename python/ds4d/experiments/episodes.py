"""What each recorded rollout's hand and object did: the measures behind a failure's account.

``python -m ds4d.experiments episodes ROLLOUTS.hdf5 [MORE.hdf5 ...] [--object-symmetry-deg D]
[--json]`` reads files of ``python -m ds4d.robomimic.eval --dataset_path OUT --dataset_obs``
(robomimic's ``run_trained_agent.py`` layout), or any robomimic low-dim dataset whose
observations hold ``robot0_eef_pos``, ``robot0_eef_quat``, ``robot0_gripper_qpos`` and ``object``
(its first seven values the object's position and xyzw quaternion: ds4d's and robosuite's Lift,
Can and Square), and measures every episode at one step: its first close (the first gripper
action above 0), or, where it never closes, the hand's nearest approach to the object's origin.
There:

- the hand's distance from the object's origin in x-y and its height over it;
- the hand's yaw against the object's, folded into +-D/2 (D the object's symmetry: 90 for Lift's
  cube; the hand's yaw is its frame's x axis, as ds4d's expert reads it);
- how far the object had moved in x-y from its start by then;

and over the whole episode the object's highest lift over its start and, after the first close,
the fingers' narrowest opening (``robot0_gripper_qpos[0] - [1]``). Success is a reward of the
env's ``reward_scale`` (``env_args``) on some step, as robosuite's and ds4d's rewards are. The
summary gives the medians of successes and failures side by side, over all the files together
(``docs/table2.md``, stop 38).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from ds4d.experiments.trim import success_reward, success_steps

REQUIRED_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object")


class EpisodesError(ValueError):
    """A file this account cannot read (the message says which and why)."""


def _yaw_deg(quat_xyzw: np.ndarray) -> float:
    """Heading of the frame's x axis in the world's x-y plane, degrees."""
    x, y, z, w = (float(v) for v in quat_xyzw)
    return math.degrees(math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z)))


def _fold(angle_deg: float, period_deg: float) -> float:
    """``angle`` folded into [-period/2, period/2)."""
    return (angle_deg + period_deg / 2.0) % period_deg - period_deg / 2.0


def _episode(name: str, group, reward_scale: float, symmetry_deg: float) -> dict[str, Any]:
    if "obs" not in group:
        raise EpisodesError(
            f"{name}: no observations (record rollouts with --dataset_path and --dataset_obs)"
        )
    obs = group["obs"]
    missing = [k for k in REQUIRED_KEYS if k not in obs] + [
        k for k in ("actions", "rewards") if k not in group
    ]
    if missing:
        raise EpisodesError(f"{name}: lacks {', '.join(missing)}")
    hand = obs["robot0_eef_pos"][()].astype(np.float64)
    hand_quat = obs["robot0_eef_quat"][()]
    fingers = obs["robot0_gripper_qpos"][()]
    obj = obs["object"][()].astype(np.float64)
    actions = group["actions"][()]
    rewards = group["rewards"][()].reshape(-1)
    if obj.ndim != 2 or obj.shape[1] < 7:
        raise EpisodesError(f"{name}: object holds {obj.shape[1:]} values a step, not 7 or more")
    for key, array, width in (
        ("robot0_eef_pos", hand, 3),
        ("robot0_eef_quat", hand_quat, 4),
        ("robot0_gripper_qpos", fingers, 2),
    ):
        if array.ndim != 2 or array.shape[1] != width:
            raise EpisodesError(f"{name}: {key} has shape {array.shape}, not (steps, {width})")
    if actions.ndim != 2 or actions.shape[1] < 1:
        raise EpisodesError(f"{name}: actions have shape {actions.shape}, not (steps, dims)")
    steps = len(actions)
    if not (len(hand) == len(obj) == len(fingers) == len(hand_quat) == len(rewards) == steps):
        raise EpisodesError(f"{name}: its arrays disagree in length")
    if steps == 0:
        raise EpisodesError(f"{name}: no steps")
    opening = fingers[:, 0] - fingers[:, 1]
    closes = np.nonzero(actions[:, -1] > 0)[0]
    if len(closes):
        at, at_kind = int(closes[0]), "first close"
    else:
        at, at_kind = int(np.argmin(np.linalg.norm(hand - obj[:, :3], axis=1))), "nearest approach"
    moved = np.linalg.norm(obj[: at + 1, :2] - obj[0, :2], axis=1).max()
    seed = group.attrs.get("seed")
    return {
        "demo": name,
        "seed": None if seed is None else int(seed),
        "steps": steps,
        "success": bool(len(success_steps(rewards, reward_scale))),
        "first_close_step": int(closes[0]) if len(closes) else None,
        "measured_at": at_kind,
        "measured_step": at,
        "hand_object_xy_m": float(np.linalg.norm(hand[at, :2] - obj[at, :2])),
        "hand_over_object_m": float(hand[at, 2] - obj[at, 2]),
        "yaw_error_deg": _fold(_yaw_deg(hand_quat[at]) - _yaw_deg(obj[at, 3:7]), symmetry_deg),
        "object_start_yaw_deg": _fold(_yaw_deg(obj[0, 3:7]), symmetry_deg),
        "object_moved_before_m": float(moved),
        "object_lift_max_m": float(obj[:, 2].max() - obj[0, 2]),
        "opening_min_after_close_m": float(opening[at:].min()) if len(closes) else None,
    }


def _read(path: Path, object_symmetry_deg: float) -> tuple[list[dict[str, Any]], str | None]:
    import h5py

    if not path.is_file():
        raise EpisodesError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as error:
        raise EpisodesError(f"{path}: not an HDF5 file ({error})") from error
    with f:
        if "data" not in f or not len(f["data"]):
            raise EpisodesError(f"{path}: no data/demo_N episodes (robomimic's layout)")
        try:
            env_args = json.loads(f["data"].attrs.get("env_args", "{}"))
        except (TypeError, ValueError):
            env_args = {}
        if not isinstance(env_args, dict):
            env_args = {}
        try:
            reward_scale = success_reward(env_args)
        except (AttributeError, TypeError, ValueError) as error:  # TrimError is a ValueError
            raise EpisodesError(f"{path}: env_args' reward_scale is unusable ({error})") from error
        names = sorted(
            (d for d in f["data"] if re.fullmatch(r"demo_\d+", d)), key=lambda d: int(d[5:])
        )
        if not names:
            raise EpisodesError(f"{path}: no data/demo_N episodes (robomimic's layout)")
        episodes = [
            {"file": str(path)} | _episode(n, f[f"data/{n}"], reward_scale, object_symmetry_deg)
            for n in names
        ]
    return episodes, env_args.get("env_version")


def account(
    paths: list[Path | str] | Path | str, object_symmetry_deg: float = 90.0
) -> dict[str, Any]:
    """Every episode's measures (see the module) and the successes' and failures' medians."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if not paths:
        raise EpisodesError("no rollout files given")
    if not object_symmetry_deg > 0:
        raise EpisodesError(f"the object's symmetry must be above 0 degrees: {object_symmetry_deg}")
    episodes: list[dict[str, Any]] = []
    versions: list[str | None] = []
    for path in paths:
        rows, version = _read(Path(path), object_symmetry_deg)
        episodes += rows
        versions.append(version)
    fields = (
        "hand_object_xy_m",
        "hand_over_object_m",
        "yaw_error_deg",
        "object_moved_before_m",
        "object_lift_max_m",
    )

    def medians(rows: list[dict[str, Any]]) -> dict[str, float | None]:
        out: dict[str, float | None] = {}
        for k in fields:
            values = [abs(r[k]) if k == "yaw_error_deg" else r[k] for r in rows]
            out[k] = float(np.median(values)) if values else None
        return out

    wins = [e for e in episodes if e["success"]]
    losses = [e for e in episodes if not e["success"]]
    return {
        "paths": [str(p) for p in paths],
        "env_versions": sorted({str(v) for v in versions}),
        "object_symmetry_deg": object_symmetry_deg,
        "episodes": episodes,
        "n": len(episodes),
        "successes": len(wins),
        "median_successes": medians(wins),
        "median_failures": medians(losses),
    }


def format_account(result: dict[str, Any]) -> str:
    """The account as text: the medians side by side, then one line per failed episode."""

    def cm(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f}"

    def deg(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    ms, mf = result["median_successes"], result["median_failures"]
    lines = [
        f"{', '.join(result['paths'])}: {result['n']} episodes, {result['successes']} successes "
        f"(env {', '.join(result['env_versions'])})",
        "at the first close (or the nearest approach where none), median of successes / failures:",
        f"  hand-object x-y {cm(ms['hand_object_xy_m'])} / {cm(mf['hand_object_xy_m'])} cm, "
        f"hand over the object {cm(ms['hand_over_object_m'])} / "
        f"{cm(mf['hand_over_object_m'])} cm, |yaw error| {deg(ms['yaw_error_deg'])} / "
        f"{deg(mf['yaw_error_deg'])} deg (mod {result['object_symmetry_deg']:g}), object moved "
        f"before {cm(ms['object_moved_before_m'])} / {cm(mf['object_moved_before_m'])} cm",
    ]
    for e in result["episodes"]:
        if e["success"]:
            continue
        close = (
            "never closes"
            if e["first_close_step"] is None
            else f"first close at step {e['first_close_step']}"
        )
        opening = e["opening_min_after_close_m"]
        lines.append(
            f"  failed {Path(e['file']).name} {e['demo']} (seed {e['seed']}, {e['steps']} steps): "
            f"{close}; at step "
            f"{e['measured_step']} the hand {cm(e['hand_object_xy_m'])} cm off in x-y, "
            f"{cm(e['hand_over_object_m'])} cm over the object, yaw error "
            f"{deg(e['yaw_error_deg'])} deg, the object moved {cm(e['object_moved_before_m'])}"
            f" cm; lifted {cm(e['object_lift_max_m'])} cm at most"
            + ("" if opening is None else f"; fingers closed to {cm(opening)} cm")
        )
    return "\n".join(lines)
