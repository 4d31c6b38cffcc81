"""Train with robomimic 0.3, rolling out in ds4d:

    python -m ds4d.robomimic.train --config CFG.json [--dataset FILE] [--name N] [--debug]
                                   [--resumable [--rollout-batch N]]

The same arguments and steps as robomimic's ``scripts/train.py`` (its config factory, the
external JSON over the algorithm's defaults, its ``train()``), after ``ds4d.robomimic.register()``
so that the rollouts, success rates and videos of a ds4d dataset come from ds4d. One difference:
robomimic's ``main`` prints a failed run and exits 0; here the error propagates (exit status 1).

With ``--resumable`` the same steps run in ``ds4d.robomimic.loop``, which writes a resume state
after every epoch: the same command run again after an interruption continues from the last
finished epoch (and a finished run continues when the config asks for more epochs), and its
evaluation episodes run ``--rollout-batch`` at a time (``ds4d.robomimic.rollouts``; default 10,
1 for robomimic's one-by-one loop).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ds4d.robomimic import register
from ds4d.robomimic.rollouts import DEFAULT_ROLLOUT_BATCH


def build_config(
    config_path: str | None = None,
    algo: str | None = None,
    dataset: str | None = None,
    name: str | None = None,
    overrides: dict[str, Any] | None = None,
    debug: bool = False,
):
    """robomimic's config for a run, as its ``scripts/train.py`` makes it (``overrides``: a
    nested dict applied last, e.g. ``{"train": {"num_epochs": 2}}``). Returns it locked."""
    from robomimic.config import config_factory

    if config_path is not None:
        with open(config_path) as f:
            ext_cfg = json.load(f)
        config = config_factory(ext_cfg["algo_name"])
        with config.values_unlocked():
            config.update(ext_cfg)
    elif algo is not None:
        config = config_factory(algo)
    else:
        raise ValueError("give a config file (--config) or an algorithm (--algo)")
    with config.values_unlocked():
        if overrides:
            config.update(overrides)
        if dataset is not None:
            config.train.data = dataset
        if name is not None:
            config.experiment.name = name
    if debug:
        # robomimic's --debug: 3 gradient steps per epoch, 2 epochs, 2 short rollouts per epoch
        config.unlock()
        config.lock_keys()
        config.experiment.epoch_every_n_steps = 3
        config.experiment.validation_epoch_every_n_steps = 3
        config.train.num_epochs = 2
        config.experiment.rollout.rate = 1
        config.experiment.rollout.n = 2
        config.experiment.rollout.horizon = 10
    config.lock()
    return config


def run(config, resumable: bool = False, rollout_batch: int = DEFAULT_ROLLOUT_BATCH) -> None:
    """robomimic's ``train(config, device)`` with ds4d registered; with ``resumable``, the
    resumable loop of ``ds4d.robomimic.loop`` (its rollouts ``rollout_batch`` at a time)."""
    import robomimic.utils.torch_utils as TorchUtils

    register()
    device = TorchUtils.get_torch_device(try_to_use_cuda=config.train.cuda)
    if resumable:
        from ds4d.robomimic.loop import train as train_resumable

        result = train_resumable(config, device, rollout_batch=rollout_batch)
        if result["resumed_from_epoch"]:
            print(f"resumed after epoch {result['resumed_from_epoch']}")
        return
    from robomimic.scripts.train import train

    train(config, device=device)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ds4d.robomimic.train", description=__doc__)
    parser.add_argument("--config", help="robomimic config JSON (overrides the defaults)")
    parser.add_argument("--algo", help="algorithm name, when no --config is given")
    parser.add_argument("--name", help="experiment name (overrides the config's)")
    parser.add_argument("--dataset", help="dataset path (overrides the config's)")
    parser.add_argument("--debug", action="store_true", help="robomimic's short debug run")
    parser.add_argument(
        "--resumable",
        action="store_true",
        help="write a resume state every epoch and continue from it when run again",
    )
    parser.add_argument(
        "--rollout-batch",
        type=int,
        default=DEFAULT_ROLLOUT_BATCH,
        help="with --resumable: evaluation episodes a policy call serves (default "
        f"{DEFAULT_ROLLOUT_BATCH}; 1: robomimic's one-by-one rollouts)",
    )
    args = parser.parse_args(argv)
    if args.rollout_batch < 1:
        parser.error("--rollout-batch must be at least 1")
    if args.rollout_batch != DEFAULT_ROLLOUT_BATCH and not args.resumable:
        parser.error("--rollout-batch needs --resumable (robomimic's train() rolls out one by one)")
    try:
        config = build_config(args.config, args.algo, args.dataset, args.name, debug=args.debug)
    except (OSError, ValueError, KeyError) as error:
        print(f"ds4d.robomimic.train: {error}", file=sys.stderr)
        return 2
    run(config, resumable=args.resumable, rollout_batch=args.rollout_batch)
    print("finished run successfully!")
    return 0


if __name__ == "__main__":
    sys.exit(main())
