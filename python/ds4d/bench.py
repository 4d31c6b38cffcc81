"""``python -m ds4d.bench``: what stepping ds4d from Python costs, against the native figures
measured in the same run.

- env steps/s from Python, low-dim and with two 84x84 cameras, against ``ds4d bench env`` and
  ``ds4d bench record --images`` (the native env with the scripted expert, and its per-step env
  and camera costs). Both sides run the same episodes: Python replays the actions the scripted
  expert took in a ``ds4d record`` of the same seeds, so the physics is the same bit for bit.
  Native and Python samples alternate, so a change of machine load hits both; medians.
- rollout episodes per second of a trivial policy (uniform random actions) with 1, 2 and 4
  threads, one env per thread (the GIL is released while an env steps).
- with ``--rollouts`` instead: robomimic image policies' evaluation rollouts, robomimic's own
  one-by-one loop against ``ds4d.robomimic.rollouts``' batches (``ds4d.robomimic.bench``;
  needs robomimic and torch).

The native binary: ``--bin``, else ``$DS4D_BIN``, else ``ds4d`` on the PATH, else
``./target/release/ds4d``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

import ds4d

CAMERAS = ("agentview", "robot0_eye_in_hand")


def find_binary(explicit: str | None) -> Path:
    for candidate in (explicit, os.environ.get("DS4D_BIN"), shutil.which("ds4d")):
        if candidate and Path(candidate).exists():
            return Path(candidate)
    local = Path("target/release/ds4d")
    if local.exists():
        return local
    raise SystemExit("ds4d.bench: no ds4d binary (give --bin, set DS4D_BIN or build it)")


def native_json(binary: Path, *args: str) -> dict[str, Any]:
    out = subprocess.run([str(binary), *args, "--json"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def recorded_episodes(binary: Path, task: str, episodes: int, workdir: Path) -> list:
    """(seed, actions) of scripted episodes from seed 0, as ``ds4d record`` stores them."""
    import h5py

    path = workdir / f"{task}.hdf5"
    subprocess.run(
        [str(binary), "record", "--task", task, "--policy", "scripted"]
        + ["--episodes", str(episodes), "--seed", "0", "--out", str(path)],
        check=True,
        capture_output=True,
    )
    with h5py.File(path, "r") as f:
        names = sorted(f["data"], key=lambda n: int(n.split("_")[1]))
        return [(int(f["data"][n].attrs["seed"]), f["data"][n]["actions"][()]) for n in names]


def python_steps_per_s(env: ds4d.Env, episodes: list, steps: int) -> float:
    """Replays recorded episodes (looping) for ``steps`` steps; env steps per second."""
    done = 0
    start = time.perf_counter()
    while done < steps:
        for seed, actions in episodes:
            env.reset(seed=seed)
            for action in actions:
                env.step(action)
                done += 1
                if done == steps:
                    break
            if done == steps:
                break
    return steps / (time.perf_counter() - start)


def rollout_rate(task: str, threads: int, episodes_per_thread: int, horizon: int) -> float:
    """Episodes per second of ``threads`` threads, each with its own env and random policy."""
    envs = [ds4d.Env(task, seed=1000 * k, horizon=horizon) for k in range(threads)]

    def run(k: int) -> None:
        rng = np.random.default_rng(k)
        env = envs[k]
        for _ in range(episodes_per_thread):
            env.reset()
            done = False
            while not done:
                _obs, _reward, done, _info = env.step(rng.uniform(-1, 1, 7))

    workers = [threading.Thread(target=run, args=(k,), name=f"rollout-{k}") for k in range(threads)]
    start = time.perf_counter()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    return threads * episodes_per_thread / (time.perf_counter() - start)


def run(task: str, samples: int, steps: int, binary: Path) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="ds4d-bench-") as tmp:
        episodes = recorded_episodes(binary, task, 6, Path(tmp))
    low_dim = ds4d.Env(task)
    with_cameras = ds4d.Env(task, cameras=CAMERAS, camera_size=(84, 84))
    native, python, native_cam_us, python_cam_us = [], [], [], []
    for _ in range(samples):
        report = native_json(
            binary,
            "bench",
            "env",
            "--task",
            task,
            "--steps",
            str(steps),
            "--samples",
            "3",
            "--actions",
            "expert",
        )
        native.append(report["env_steps_per_sec"])
        python.append(python_steps_per_s(low_dim, episodes, steps))
        record = native_json(
            binary, "bench", "record", "--task", task, "--images", "--episodes", "2"
        )
        native_cam_us.append(
            record["env_step_us_per_step_median"] + record["cameras_us_per_step_median"]
        )
        python_cam_us.append(1e6 / python_steps_per_s(with_cameras, episodes, steps // 2))
    native_rate = statistics.median(native)
    python_rate = statistics.median(python)
    native_cam = 1e6 / statistics.median(native_cam_us)
    python_cam = 1e6 / statistics.median(python_cam_us)
    threads = {
        str(n): rollout_rate(task, n, episodes_per_thread=max(2, 8 // n), horizon=100)
        for n in (1, 2, 4)
    }
    return {
        "task": task,
        "samples": samples,
        "cpus": os.cpu_count(),
        "low_dim": {
            "native_steps_per_s": native_rate,
            "python_steps_per_s": python_rate,
            "python_overhead": native_rate / python_rate - 1.0,
            "native_samples": native,
            "python_samples": python,
        },
        "two_cameras_84x84": {
            "native_steps_per_s": native_cam,
            "python_steps_per_s": python_cam,
            "python_overhead": native_cam / python_cam - 1.0,
        },
        "target_overhead": 0.10,
        "rollout_episodes_per_s": threads,
        "rollout_horizon": 100,
    }


def to_text(r: dict[str, Any]) -> str:
    low, cam, thr = r["low_dim"], r["two_cameras_84x84"], r["rollout_episodes_per_s"]
    return (
        f"ds4d.bench: {r['task']}, medians of {r['samples']} alternating samples, "
        f"{r['cpus']} CPUs\n"
        f"low-dim:          native {low['native_steps_per_s']:.0f} steps/s, Python "
        f"{low['python_steps_per_s']:.0f} steps/s: Python costs "
        f"{100 * low['python_overhead']:+.1f}% (target at most +10%)\n"
        f"2 cameras 84x84:  native {cam['native_steps_per_s']:.0f} steps/s, Python "
        f"{cam['python_steps_per_s']:.0f} steps/s: Python costs "
        f"{100 * cam['python_overhead']:+.1f}%\n"
        f"rollouts (random policy, horizon {r['rollout_horizon']}): "
        + ", ".join(f"{n} thread(s) {v:.2f} episodes/s" for n, v in thr.items())
        + "\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ds4d.bench", description=__doc__)
    parser.add_argument("--task", default="lift")
    parser.add_argument("--samples", type=int, default=5, help="alternating native/Python samples")
    parser.add_argument("--steps", type=int, default=400, help="env steps per low-dim sample")
    parser.add_argument("--bin", help="the ds4d binary")
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--rollouts",
        action="store_true",
        help="robomimic image policies' rollouts: one by one against batched",
    )
    parser.add_argument("--episodes", type=int, default=10, help="--rollouts: episodes a sample")
    parser.add_argument("--horizon", type=int, default=40, help="--rollouts: steps an episode")
    parser.add_argument("--batch", type=int, default=10, help="--rollouts: episodes a call")
    parser.add_argument(
        "--policies",
        default="bc,bc_rnn",
        help="--rollouts: of bc, bc_rnn, bcq (robomimic's BCQ loop: about 4 s a step)",
    )
    args = parser.parse_args(argv)
    if args.rollouts:
        from ds4d.robomimic import bench as rollout_bench

        if min(args.episodes, args.horizon, args.batch, args.samples) < 1:
            parser.error("--episodes, --horizon, --batch and --samples must be at least 1")
        policies = tuple(p for p in args.policies.split(",") if p)
        unknown = sorted(set(policies) - {"bc", "bc_rnn", "bcq"})
        if unknown or not policies:
            parser.error(f"--policies takes bc, bc_rnn and bcq, not {','.join(unknown)}")
        found = find_binary(args.bin)
        report = rollout_bench.run(
            found, args.episodes, args.horizon, args.batch, args.samples, policies
        )
        print(json.dumps(report, indent=2) if args.json else rollout_bench.to_text(report), end="")
        return 0
    report = run(args.task, max(1, args.samples), max(10, args.steps), find_binary(args.bin))
    print(json.dumps(report, indent=2) if args.json else to_text(report), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
