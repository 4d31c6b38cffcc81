"""Copies of the experiment's datasets whose demonstrations end at their first success.

ds4d records a demonstration until its success has held ``success_hold_steps`` control steps
(10 for every task, as robosuite's ``collect_human_demonstrations`` does), so each demo ends with
that many steps of holding the finished task. ``trim`` writes a copy of a datasets folder
(``python -m ds4d.experiments datasets``) in which every demo ends ``keep_steps`` steps into its
success (1: at the first success step), with its own manifests and ``datasets.json``, so that
``table2 --datasets OUT`` runs the same cells on it. The success step is read from ``rewards``:
robosuite's reward (ds4d's) is ``reward_scale`` exactly on a successful step and less on every
other step, shaped or sparse.

Every per-step array (``actions``, ``actions_abs``, ``rewards``, ``dones``, ``states``, each
``obs`` and ``next_obs`` key, images too) is cut at the same step, ``dones`` is 1 at the new last
step, ``num_samples`` and ``/data``'s ``total`` follow, and the masks are copied unchanged (they
name demos). A master's ``input_stream`` is kept whole: it is the session's timed record, not a
per-step array. Other top-level groups of the source (the failed attempts under ``/rejected``)
are not copied; the source file is never changed.
"""

from __future__ import annotations

import fnmatch
import json
import os
from pathlib import Path
from typing import Any

from ds4d.experiments.datasets import (
    _write_json_atomic,
    check_dataset,
    load_manifests,
    write_index,
)

#: Relative tolerance on ``reward >= reward_scale`` (rewards are stored as float64).
_SUCCESS_RTOL = 1e-9


class TrimError(ValueError):
    """A dataset that cannot be trimmed (no success step in a demo, not a robomimic file)."""


def success_reward(env_args: dict[str, Any]) -> float:
    """The env's ``reward_scale``: the reward of a successful step (``TrimError`` where none is)."""
    scale = (env_args.get("env_kwargs") or {}).get("reward_scale", 1.0)
    if scale is None or not float(scale) > 0.0:
        raise TrimError(f"env_args' reward_scale is {scale!r}: no reward marks a success")
    return float(scale)


def success_steps(rewards, reward: float):
    """The indices of the steps whose reward marks a success (``success_reward``)."""
    import numpy as np

    return np.nonzero(np.asarray(rewards) >= reward * (1 - _SUCCESS_RTOL))[0]


def end_at_first_success(src: Path, dst: Path, keep_steps: int = 1) -> dict[str, Any]:
    """Writes ``dst``: ``src`` with every demo ending ``keep_steps`` steps into its success
    (never past its recorded end). Returns ``{"demos", "samples_before", "samples",
    "steps_removed_per_demo"}``; raises ``TrimError`` naming the demo without a success step.
    ``dst`` appears only once complete (written beside it, then renamed)."""
    import h5py
    import numpy as np

    if keep_steps < 1:
        raise TrimError(f"keep_steps must be at least 1, not {keep_steps}")
    src, dst = Path(src), Path(dst)
    tmp = dst.with_name(f".{dst.name}.tmp-{os.getpid()}")
    removed: list[int] = []
    before = after = 0
    try:
        with h5py.File(src, "r") as fi, h5py.File(tmp, "w") as fo:
            if "data" not in fi:
                raise TrimError(f"{src}: not a robomimic dataset (no data group)")
            if "env_args" not in fi["data"].attrs:
                raise TrimError(f"{src}: /data has no env_args")
            success_at = success_reward(json.loads(fi["data"].attrs["env_args"]))
            for k, v in fi.attrs.items():
                fo.attrs[k] = v
            if "mask" in fi:
                fi.copy("mask", fo)
            data = fo.create_group("data")
            for k, v in fi["data"].attrs.items():
                data.attrs[k] = v
            for name in sorted(fi["data"], key=lambda n: int(n.split("_")[-1])):
                demo = fi["data"][name]
                if "actions" not in demo or "rewards" not in demo:
                    raise TrimError(f"{src}: {name} has no actions or rewards")
                n = len(demo["actions"])
                hits = success_steps(demo["rewards"][:], success_at)
                if len(hits) == 0:
                    raise TrimError(f"{src}: {name} has no success step (rewards < {success_at})")
                end = min(n, int(hits[0]) + keep_steps)
                out = data.create_group(name)
                for k, v in demo.attrs.items():
                    out.attrs[k] = v
                out.attrs["num_samples"] = end
                out.attrs["trimmed_from_steps"] = n
                for key, item in demo.items():
                    if isinstance(item, h5py.Group):
                        group = out.create_group(key)
                        for sub, array in item.items():
                            group.create_dataset(sub, data=array[:end], **_layout(array))
                    elif key == "input_stream" or item.shape[:1] != (n,):
                        demo.copy(key, out)
                    elif key == "dones":
                        dones = np.zeros(end, dtype=item.dtype)
                        dones[-1] = 1
                        out.create_dataset(key, data=dones)
                    else:
                        out.create_dataset(key, data=item[:end], **_layout(item))
                before += n
                after += end
                removed.append(n - end)
            data.attrs["total"] = after
        os.replace(tmp, dst)
    finally:
        if tmp.exists():
            tmp.unlink()
    return {
        "demos": len(removed),
        "samples_before": before,
        "samples": after,
        "steps_removed_per_demo": float(np.mean(removed)) if removed else 0.0,
    }


def _layout(array) -> dict[str, Any]:
    """The source array's compression, so image datasets stay as small as they were."""
    if array.compression is None:
        return {}
    return {"compression": array.compression, "compression_opts": array.compression_opts}


def trim_folder(
    datasets: Path,
    out: Path,
    only: list[str] | tuple[str, ...] = (),
    keep_steps: int = 1,
    echo=print,
) -> list[dict[str, Any]]:
    """Trims every complete dataset of ``datasets`` (those matching ``only``'s patterns, when
    given) into ``out``, with manifests whose spec carries ``trim`` (``first-success``, or
    ``first-success+N`` for N more steps) and whose source says so, and ``out/datasets.json``.
    Returns the new manifests."""
    datasets, out = Path(datasets), Path(out)
    if datasets.resolve() == out.resolve():
        raise TrimError("--out must be another folder than --datasets")
    manifests = [
        m
        for m in load_manifests(datasets)
        if not only or any(fnmatch.fnmatchcase(m["spec"]["name"], p) for p in only)
    ]
    if not manifests:
        raise TrimError(
            f"{datasets}: no complete dataset{' matches ' + str(list(only)) if only else ''}"
        )
    done = [m["spec"]["name"] for m in manifests if "trim" in m["spec"]]
    if done:
        raise TrimError(f"{', '.join(done)}: trimmed already")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for manifest in manifests:
        name = manifest["spec"]["name"]
        dst = out / f"{name}.hdf5"
        counts = end_at_first_success(Path(manifest["path"]), dst, keep_steps)
        summary = check_dataset(dst, images=bool(manifest["spec"].get("images")))
        if keep_steps == 1:
            label, steps = "first-success", "at its first success step"
        else:
            label, steps = f"first-success+{keep_steps - 1}", f"{keep_steps} steps into its success"
        new = {k: v for k, v in manifest.items() if k not in ("path", "reused")}
        new.update(summary)
        new["spec"] = dict(manifest["spec"], trim=label)
        new["source"] = f"{manifest.get('source', name)}; every demo ends {steps}"
        new["trimmed_from"] = str(Path(manifest["path"]))
        new["samples_before_trim"] = counts["samples_before"]
        _write_json_atomic(out / f"{name}.json", new)
        new["path"] = str(dst.resolve())
        written.append(new)
        echo(
            f"{name}: {counts['demos']} demos, {counts['samples_before']} -> {counts['samples']} "
            f"samples ({counts['steps_removed_per_demo']:.1f} steps a demo removed) -> {dst}"
        )
    write_index(out, written, {}, made=[m["spec"]["name"] for m in written])
    return written
