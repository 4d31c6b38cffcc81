"""Evaluation rollouts in batches: robomimic's ``TrainUtils.rollout_with_stats`` with the policy
asked for several ds4d episodes' actions in one call.

robomimic rolls its episodes out one after another, one observation a policy call. On a CPU an
image policy's call is mostly fixed cost (two ResNet-18 passes on one 84x84 image take three
times as long per image as on ten), so ``rollout_with_stats`` here runs ``batch_size`` episodes
side by side, each in its own ``EnvDS4D`` (copies of the evaluation env, made once and kept),
and stacks their observations into one ``policy.policy.get_action`` call. Each episode is
robomimic's ``run_rollout``: the same episode seeds in the same order (the env's
``next_seed`` on, which ends ``num_episodes`` further as after robomimic's loop), the same
observation preparation (normalisation per observation, then tensors on the policy's device),
the same step, reward sum, success (``is_success()["task"]`` at any step), ending (done, or
success with ``terminate_on_success``, or one of the env's ``rollout_exceptions``) and the
same statistics (``Return``, ``Horizon``, ``Success_Rate``, ``time``; their means and
``Time_Episode``, all episodes' minutes). An episode that ends leaves the batch; a recurrent
policy's hidden state (robomimic's BC-RNN keeps it on the algorithm) loses the same rows, so
every episode sees exactly what it would alone. Only the random draws of a stochastic policy
(a GMM head, BCQ's action sampler) come in another order: the same distribution, not the same
numbers. For BCQ, whose action choice encodes each image once per sampled action (100 times),
the image encoders encode each distinct image once (``encode_tiles_once``).

Batches are used for robomimic's BC family (BC, BC-GMM, BC-VAE, BC-RNN, BC-RNN-GMM) and BCQ
family, on ``EnvDS4D`` envs without goals or videos; anything else (and ``batch_size`` 1) is
handed to robomimic's own ``rollout_with_stats``.
"""

from __future__ import annotations

import contextlib
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from ds4d.robomimic.env import EnvDS4D

#: Episodes a policy call serves: the ResNet-18 encoders' cost per image on one CPU thread
#: levels off from about 10 images a batch (12.7 ms against 38.6 ms alone).
DEFAULT_ROLLOUT_BATCH = 10


def batchable(policy: Any, envs: dict[str, Any]) -> bool:
    """Whether ``policy`` (a ``RolloutPolicy``) and ``envs`` run here in batches: robomimic's
    BC or BCQ family (whose per-episode state, if any, is known) on ``EnvDS4D`` envs."""
    from robomimic.algo.bc import BC
    from robomimic.algo.bcq import BCQ

    algo = getattr(policy, "policy", None)
    return isinstance(algo, BC | BCQ) and all(isinstance(env, EnvDS4D) for env in envs.values())


def rollout_with_stats(
    policy,
    envs,
    horizon,
    use_goals=False,
    num_episodes=None,
    render=False,
    video_dir=None,
    video_path=None,
    epoch=None,
    video_skip=5,
    terminate_on_success=False,
    verbose=False,
    batch_size: int = DEFAULT_ROLLOUT_BATCH,
):
    """robomimic's ``TrainUtils.rollout_with_stats`` (same arguments and returns: the mean
    statistics per env, and the video paths), running ``batch_size`` episodes at a time."""
    import robomimic.utils.train_utils as TrainUtils

    if batch_size < 1:
        raise ValueError(f"rollout batch_size must be at least 1, not {batch_size}")
    sequential = (
        batch_size == 1
        or use_goals
        or render
        or video_dir is not None
        or video_path is not None
        or not batchable(policy, envs)
    )
    if sequential:
        return TrainUtils.rollout_with_stats(
            policy=policy,
            envs=envs,
            horizon=horizon,
            use_goals=use_goals,
            num_episodes=num_episodes,
            render=render,
            video_dir=video_dir,
            video_path=video_path,
            epoch=epoch,
            video_skip=video_skip,
            terminate_on_success=terminate_on_success,
            verbose=verbose,
        )
    all_rollout_logs = OrderedDict()
    for env_name, env in envs.items():
        print(
            f"rollout: env={env.name}, horizon={horizon}, use_goals={use_goals}, "
            f"num_episodes={num_episodes}, {batch_size} at a time"
        )
        episodes = run_rollouts(
            policy, env, horizon, num_episodes, terminate_on_success, batch_size
        )
        rollout_logs = {k: [e[k] for e in episodes] for k in episodes[0]}
        rollout_logs_mean = {k: np.mean(v) for k, v in rollout_logs.items()}
        rollout_logs_mean["Time_Episode"] = np.sum(rollout_logs["time"]) / 60.0
        all_rollout_logs[env_name] = rollout_logs_mean
    return all_rollout_logs, OrderedDict()


def _copies(env: EnvDS4D, count: int) -> list[EnvDS4D]:
    """``count`` envs for one batch: ``env`` itself, then copies made once and kept on it."""
    kept = env.rollout_copies
    while len(kept) < count - 1:
        kept.append(env.copy())
    return [env] + kept[: count - 1]


def run_rollouts(
    policy,
    env: EnvDS4D,
    horizon: int,
    num_episodes: int,
    terminate_on_success: bool = False,
    batch_size: int = DEFAULT_ROLLOUT_BATCH,
    record: Callable[[dict[str, Any]], None] | None = None,
    record_obs: bool = False,
) -> list[dict[str, float]]:
    """``num_episodes`` of robomimic's ``run_rollout`` from ``env``'s next seed on, in batches;
    each episode's statistics (``Return``, ``Horizon``, ``Success_Rate``, ``time``: its share of
    its batch's wall time), in seed order. ``env``'s next seed ends ``num_episodes`` further.
    With ``record``, each episode's trajectory is handed to it when its batch ends, in seed
    order, as robomimic's ``run_trained_agent.rollout`` returns one (``actions``, ``rewards``,
    ``dones``, ``states``: the state before each step, ``initial_state_dict``; with
    ``record_obs`` also ``obs`` and ``next_obs``, unprocessed for a dataset).
    Raises ``ValueError`` for a policy or env ``batchable`` refuses."""
    if not batchable(policy, {"env": env}):
        algo = type(getattr(policy, "policy", policy)).__name__
        raise ValueError(
            f"batched rollouts run robomimic's BC and BCQ families on EnvDS4D, not {algo} on "
            f"{type(env).__name__}: use robomimic's own rollouts (batch size 1)"
        )
    first_seed = int(env.env.next_seed)
    episodes: list[dict[str, float]] = []
    for start in range(0, num_episodes, batch_size):
        seeds = list(range(first_seed + start, first_seed + min(start + batch_size, num_episodes)))
        started = time.time()
        trajectories = _Trajectories(len(seeds), record_obs) if record is not None else None
        with encode_tiles_once(policy.policy):
            episodes += _run_batch_steps(
                policy, _copies(env, len(seeds)), seeds, horizon, terminate_on_success, trajectories
            )
        if trajectories is not None:
            for trajectory in trajectories.finished():
                record(trajectory)
        # robomimic shows a progress bar per episode; one line a batch here
        done = int(sum(e["Success_Rate"] for e in episodes))
        print(
            f"rollout episodes {len(episodes)}/{num_episodes} (seeds to {seeds[-1]}): "
            f"{done} successes, {time.time() - started:.0f} s for this batch",
            flush=True,
        )
    env.env.next_seed = first_seed + num_episodes
    return episodes


def _prepare(policy, observations: list[dict[str, np.ndarray]]) -> dict[str, Any]:
    """RolloutPolicy's ``_prepare_observation`` for a batch: each observation normalised as
    robomimic does one (its statistics carry a batch axis of 1), then stacked."""
    import robomimic.utils.obs_utils as ObsUtils
    import robomimic.utils.tensor_utils as TensorUtils

    stats = policy.obs_normalization_stats
    if stats is not None:
        observations = [
            ObsUtils.normalize_obs(ob, obs_normalization_stats=stats) for ob in observations
        ]
    batch = {k: np.stack([ob[k] for ob in observations]) for k in observations[0]}
    batch = TensorUtils.to_tensor(batch)
    batch = TensorUtils.to_device(batch, policy.policy.device)
    return TensorUtils.to_float(batch)


def _keep_rows(algo: Any, rows: list[int]) -> None:
    """Drops the ended episodes' rows from a recurrent policy's state (robomimic's BC-RNN: the
    hidden state, batch second; the open-loop observation, batch first)."""
    import torch

    index = torch.as_tensor(rows, dtype=torch.long)
    hidden = getattr(algo, "_rnn_hidden_state", None)
    if hidden is not None:
        if isinstance(hidden, tuple):
            algo._rnn_hidden_state = tuple(h.index_select(1, index.to(h.device)) for h in hidden)
        else:
            algo._rnn_hidden_state = hidden.index_select(1, index.to(hidden.device))
    open_loop = getattr(algo, "_open_loop_obs", None)
    if isinstance(open_loop, dict):
        algo._open_loop_obs = {
            k: v.index_select(0, index.to(v.device)) for k, v in open_loop.items()
        }


@contextlib.contextmanager
def encode_tiles_once(algo: Any):
    """BCQ's action choice tiles each observation ``num_action_samples_rollout`` times (100
    in robomimic's settings) and feeds the tiles to its action sampler, actor and critic, so
    each of their image encoders (a ResNet-18 per camera) encodes every image 100 times: 3.8 s
    a step on one CPU thread. Inside this context each image encoder of ``algo``'s networks
    encodes a tiled batch's groups once and repeats the features: where the ``n`` rows of
    every group are equal (checked), the encoder's output is the same (up to float rounding
    between batch sizes), as eval-mode encoders are deterministic row by row. Batches that are
    not such tiles are encoded as they are. Nothing is changed outside the context (the
    networks' modules and weights never are)."""
    import torch
    from robomimic.algo.bcq import BCQ
    from robomimic.models.obs_nets import ObservationEncoder

    if not isinstance(algo, BCQ):
        yield
        return
    n = int(algo.algo_config.critic.num_action_samples_rollout)
    patched = []

    def once(net, x):
        rows = x.shape[0]
        if n > 1 and rows >= n and rows % n == 0:
            groups = x.reshape(rows // n, n, *x.shape[1:])
            first = groups[:, :1]
            if torch.equal(groups, first.expand_as(groups)):
                features = type(net).forward(net, first.reshape(rows // n, *x.shape[1:]))
                return features.repeat_interleave(n, dim=0)
        return type(net).forward(net, x)

    for module in algo.nets.modules():
        if isinstance(module, ObservationEncoder):
            for net in module.obs_nets.values():
                if net is not None and "forward" not in net.__dict__:
                    net.forward = lambda x, net=net: once(net, x)
                    patched.append(net)
    try:
        yield
    finally:
        for net in patched:
            del net.forward


@contextlib.contextmanager
def unprocessing_copies():
    """robomimic 0.3.0's image unprocessing (``ObsUtils.unprocess_obs`` for a dataset: channels
    last, times 255, uint8) multiplies the frame it is given in place, so the observation a
    rollout goes on to feed its policy is scaled too: its ``run_trained_agent --dataset_obs``
    then feeds an image policy frames 255 times too bright from the second step on, and
    records those frames overflowed (measured with robomimic's own ``rollout``, ``return_obs``:
    a Lift image BC-RNN checkpoint of table2's sweep failed both episodes it succeeds in at
    steps 75 and 56 without the recording, its recorded frames' mean 61 from step 1 where step 0
    has 195; inside this context both succeed as without recording, frames 194-195).

    Inside this context the image modality's unprocessor works on a copy (a custom unprocessor
    set before still runs, on the copy); the previous one is restored after."""
    import robomimic.utils.obs_utils as ObsUtils

    modality = ObsUtils.ImageModality
    previous = modality._custom_obs_unprocessor
    unprocess = previous if previous is not None else modality._default_obs_unprocessor

    def on_copy(obs):
        return unprocess(obs.clone() if hasattr(obs, "clone") else np.array(obs, copy=True))

    modality.set_obs_unprocessor(on_copy)
    try:
        yield
    finally:
        modality.set_obs_unprocessor(previous)


class _Trajectories:
    """One batch's trajectories, step by step, in robomimic's ``rollout`` layout."""

    def __init__(self, count: int, with_obs: bool) -> None:
        self.with_obs = with_obs
        keys = ("actions", "rewards", "dones", "states") + (("obs", "next_obs") if with_obs else ())
        self.steps: list[dict[str, list]] = [{k: [] for k in keys} for _ in range(count)]
        self.initial: list[dict[str, Any]] = [{} for _ in range(count)]

    def start(self, i: int, env: EnvDS4D) -> None:
        self.initial[i] = env.get_state()

    def add(self, i, state, obs, action, reward, done, next_obs) -> None:
        import robomimic.utils.obs_utils as ObsUtils

        step = self.steps[i]
        step["actions"].append(np.array(action))
        step["rewards"].append(reward)
        step["dones"].append(done)
        step["states"].append(state)
        if self.with_obs:
            step["obs"].append(ObsUtils.unprocess_obs_dict(obs))
            step["next_obs"].append(ObsUtils.unprocess_obs_dict(next_obs))

    def finished(self) -> list[dict[str, Any]]:
        out = []
        for step, initial in zip(self.steps, self.initial, strict=True):
            trajectory: dict[str, Any] = {"initial_state_dict": initial}
            for key, values in step.items():
                if key in ("obs", "next_obs"):
                    names = values[0] if values else ()
                    trajectory[key] = {k: np.array([v[k] for v in values]) for k in names}
                else:
                    trajectory[key] = np.array(values)
            out.append(trajectory)
        return out


def _run_batch_steps(
    policy,
    envs: list[EnvDS4D],
    seeds: list[int],
    horizon: int,
    terminate_on_success: bool,
    trajectories: _Trajectories | None = None,
) -> list[dict[str, float]]:
    import robomimic.utils.tensor_utils as TensorUtils

    started = time.time()
    policy.start_episode()
    observations = []
    for env, seed in zip(envs, seeds, strict=True):
        env.env.next_seed = seed
        observations.append(env.reset())
        if trajectories is not None:
            trajectories.start(len(observations) - 1, env)
    count = len(envs)
    total_reward = [0.0] * count
    success = [False] * count
    steps = [horizon] * count
    active = list(range(count))
    step_i = 0
    while active and step_i < horizon:
        batch = _prepare(policy, [observations[i] for i in active])
        actions = TensorUtils.to_numpy(policy.policy.get_action(obs_dict=batch, goal_dict=None))
        still = []
        for row, i in enumerate(active):
            env = envs[i]
            ended = False
            try:
                state = env.get_state()["states"] if trajectories is not None else None
                before = observations[i]
                observations[i], reward, done, _ = env.step(actions[row])
                if trajectories is not None:
                    trajectories.add(i, state, before, actions[row], reward, done, observations[i])
                total_reward[i] += reward
                success[i] = success[i] or bool(env.is_success()["task"])
                ended = done or (terminate_on_success and success[i])
            except env.rollout_exceptions as error:
                print(f"WARNING: got rollout exception {error}")
                ended = True
            if ended:
                steps[i] = step_i + 1
            else:
                still.append(row)
        if len(still) < len(active):
            _keep_rows(policy.policy, still)
            active = [active[row] for row in still]
        step_i += 1
    share = (time.time() - started) / count
    return [
        {
            "Return": total_reward[i],
            "Horizon": steps[i],
            "Success_Rate": float(success[i]),
            "time": share,
        }
        for i in range(count)
    ]
