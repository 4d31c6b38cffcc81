"""robomimic 0.3's training loop, resumable: the steps of its ``scripts/train.py`` ``train()``
over robomimic's own pieces (``algo_factory``, ``TrainUtils.load_data_for_training``,
``run_epoch``, ``rollout_with_stats``, ``should_save_from_rollout_logs``, ``save_model``, its
loggers), plus a resume state written after every epoch.

The resume state (``OUTPUT_DIR/NAME/resume.pt``, with a readable ``resume.json`` beside it) holds
the networks, the optimizers and learning-rate schedulers, every random generator (torch, numpy,
Python), the evaluation bookkeeping (best validation loss, best return and success rate), the
rollout curve so far, the next episode seed of each evaluation env and the run folder. It is
written through a temporary file and a rename, so a run killed at any moment (SIGKILL, a lost
Ray worker, a session that ends) leaves the state of its last finished epoch. Called again with
the same config, :func:`train` continues from the epoch after it, in the same run folder: the
same batches, the same evaluation episodes and the same weights as a run that was never stopped
(``python/tests/test_resume.py``). The number of epochs is not part of the match, so a finished
run continues when asked for more epochs. A state from another config, another dataset file or
another algorithm is not used: the earlier folder is moved aside (``NAME.before-STAMP``) and the
run starts over.

Differences from robomimic's ``train()``: no ``input()`` prompt before replacing a folder (moved
aside instead), torch's thread count is left to the caller, the evaluation episodes run several
at a time (``ds4d.robomimic.rollouts``: the same episodes and statistics, one policy call for a
batch of them), and it returns the curve.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import random
import shutil
import sys
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ds4d.robomimic.rollouts import DEFAULT_ROLLOUT_BATCH, rollout_with_stats

#: Bumped when the resume state's layout changes (an older state is then not used).
RESUME_VERSION = 1
RESUME_FILE = "resume.pt"


def _number(value: Any) -> float | None:
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def fingerprint(config) -> str:
    """What a resume state must match: the config without the epoch count and the settings that
    do not change what is learned (output folder, device, data workers), and the dataset file's
    size and modification time."""
    settings = json.loads(config.dump())
    train = settings.get("train", {})
    for key in ("num_epochs", "output_dir", "cuda", "num_data_workers"):
        train.pop(key, None)
    data = os.path.expanduser(str(config.train.data))
    try:
        stat = os.stat(data)
        settings["_dataset_file"] = [os.path.abspath(data), stat.st_size, stat.st_mtime_ns]
    except OSError:
        settings["_dataset_file"] = [os.path.abspath(data), None, None]
    blob = json.dumps(settings, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()


def _state_dicts(value: Any) -> Any:
    """An optimizer / scheduler dict (robomimic keeps lists for network ensembles) as state
    dicts."""
    if value is None:
        return None
    if isinstance(value, dict):
        return {k: _state_dicts(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_state_dicts(v) for v in value]
    return value.state_dict()


def _load_state_dicts(target: Any, saved: Any) -> None:
    if target is None or saved is None:
        return
    if isinstance(target, dict):
        for k, v in target.items():
            _load_state_dicts(v, saved[k])
    elif isinstance(target, list | tuple):
        for t, s in zip(target, saved, strict=True):
            _load_state_dicts(t, s)
    else:
        target.load_state_dict(saved)


def _rng_state() -> dict[str, Any]:
    import numpy as np
    import torch

    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    import numpy as np
    import torch

    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _ds4d_env(env: Any) -> Any:
    """The ``ds4d.Env`` inside a robomimic env (``EnvDS4D``, maybe in robomimic's wrappers),
    or None for robomimic's other envs."""
    for _ in range(8):
        if env is None or hasattr(env, "next_seed"):
            return env
        env = getattr(env, "env", None)
    return None


def _env_seeds(envs: dict[str, Any]) -> dict[str, int | None]:
    """Each ds4d evaluation env's next episode seed (robomimic's other envs: None)."""
    seeds: dict[str, int | None] = {}
    for name, env in envs.items():
        inner = _ds4d_env(env)
        seeds[name] = None if inner is None else int(inner.next_seed)
    return seeds


def _restore_env_seeds(envs: dict[str, Any], seeds: dict[str, int | None]) -> None:
    """Puts each ds4d env back at its place in the episode sequence."""
    for name, seed in seeds.items():
        inner = _ds4d_env(envs.get(name))
        if seed is not None and inner is not None:
            inner.next_seed = int(seed)


def _save_atomic(payload: dict[str, Any], path: Path, summary: dict[str, Any]) -> None:
    import torch

    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(payload, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    text_path = path.with_suffix(".json")
    tmp_text = text_path.with_name(f".{text_path.name}.tmp-{os.getpid()}")
    tmp_text.write_text(json.dumps(summary, indent=2, sort_keys=True))
    os.replace(tmp_text, text_path)


def load_resume_state(base: Path) -> dict[str, Any] | None:
    """The resume state in a run's base folder (``OUTPUT_DIR/NAME``), or None when there is none
    or it cannot be read (a folder from robomimic's own ``train()``, a damaged file)."""
    import torch

    path = base / RESUME_FILE
    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # noqa: BLE001 - any unreadable state means: start over
        return None
    if not isinstance(state, dict) or state.get("version") != RESUME_VERSION:
        return None
    return state


def _record_step_log(data_logger, step_log: dict[str, Any], kind: str, epoch: int) -> None:
    """An epoch's training or validation log under robomimic's names (``Train/Loss``,
    ``Timing_Stats/Train_Epoch``...)."""
    for k, v in step_log.items():
        name = f"Timing_Stats/{kind}_{k[5:]}" if k.startswith("Time_") else f"{kind}/{k}"
        data_logger.record(name, v, epoch)


def move_aside(base: Path) -> Path:
    """Renames a run's folder to ``<name>.before-<its mtime>`` (replacing an older one of that
    name) and returns the new path: kept, out of the way of a fresh run."""
    stamp = time.strftime("%Y%m%d%H%M%S", time.localtime(base.stat().st_mtime))
    aside = base.with_name(f"{base.name}.before-{stamp}")
    if aside.exists():
        shutil.rmtree(aside)
    base.rename(aside)
    return aside


def _new_run_dirs(base: Path) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d%H%M%S")
    run_dir = base / stamp
    for sub in ("logs", "models", "videos"):
        (run_dir / sub).mkdir(parents=True, exist_ok=True)
    return run_dir


def train(
    config,
    device,
    *,
    on_rollouts: Callable[[dict[str, Any]], None] | None = None,
    log_to_file: bool | None = None,
    rollout_batch: int = DEFAULT_ROLLOUT_BATCH,
) -> dict[str, Any]:
    """Trains ``config`` (a locked robomimic config) on ``device``, resuming from the run's
    resume state when there is one for this config. Returns ``{"curve": [...], "run_dir": ...,
    "resumed_from_epoch": N or 0, "elapsed_s": seconds over every attempt, "epochs": last}``;
    each curve entry is one env's rollout statistics at one epoch (robomimic's names:
    ``Success_Rate``, ``Return``, ``Horizon``, ``Time_Episode``...) plus ``epoch``, ``env``,
    ``episodes`` and ``wall_s``. ``on_rollouts`` is called with each new entry. The evaluation
    rollouts run ``rollout_batch`` episodes at a time (``ds4d.robomimic.rollouts``; 1:
    robomimic's own one-by-one loop)."""
    import numpy as np
    import torch
    from robomimic.utils.log_utils import PrintLogger

    from ds4d.robomimic import register

    register()
    base_dir = Path(os.path.expanduser(str(config.train.output_dir))).absolute()
    base = base_dir / str(config.experiment.name)
    config_fingerprint = fingerprint(config)
    state = load_resume_state(base)
    if state is not None and state.get("fingerprint") != config_fingerprint:
        print(f"{base}: its resume state is another config's or dataset's; starting over")
        state = None
    if state is None and base.exists():
        aside = move_aside(base)
        print(f"{base}: an earlier run without a usable resume state, moved to {aside.name}")
    if state is None:
        run_dir = _new_run_dirs(base)
        np.random.seed(config.train.seed)
        torch.manual_seed(config.train.seed)
    else:
        # the run folder is the base folder's child: a base copied elsewhere (e.g. a finished
        # cell's folder put in another sweep's runs/ to train it longer) continues in the copy
        run_dir = base / Path(state["run_dir"]).name
        for sub in ("logs", "models", "videos"):
            (run_dir / sub).mkdir(parents=True, exist_ok=True)
    terminal = (sys.stdout, sys.stderr)
    if log_to_file if log_to_file is not None else config.experiment.logging.terminal_output_to_txt:
        logger = PrintLogger(str(run_dir / "logs" / "log.txt"))
        sys.stdout = logger
        sys.stderr = logger
    try:
        return _train(
            config, device, state, config_fingerprint, base, run_dir, on_rollouts, rollout_batch
        )
    finally:
        sys.stdout, sys.stderr = terminal


def _train(
    config, device, state, config_fingerprint, base, run_dir, on_rollouts, rollout_batch
) -> dict[str, Any]:
    import numpy as np
    import psutil
    import robomimic.utils.env_utils as EnvUtils
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils
    import robomimic.utils.train_utils as TrainUtils
    import torch
    from robomimic.algo import RolloutPolicy, algo_factory
    from robomimic.utils.log_utils import DataLogger
    from torch.utils.data import DataLoader

    log_dir, ckpt_dir, video_dir = run_dir / "logs", run_dir / "models", run_dir / "videos"
    start_epoch = 0 if state is None else int(state["epoch"])
    elapsed_before = 0.0 if state is None else float(state["elapsed_s"])
    started = time.time()
    if state is None:
        print("\n============= New Training Run with Config =============")
    else:
        print(f"\n============= Resumed after epoch {start_epoch} =============")
    print(config)
    print("")

    ObsUtils.initialize_obs_utils_with_config(config)
    dataset_path = os.path.expanduser(str(config.train.data))
    if not os.path.exists(dataset_path):
        raise FileNotFoundError(f"dataset at {dataset_path} not found")
    env_meta = FileUtils.get_env_metadata_from_dataset(dataset_path=dataset_path)
    shape_meta = FileUtils.get_shape_metadata_from_dataset(
        dataset_path=dataset_path, all_obs_keys=config.all_obs_keys, verbose=True
    )
    if config.experiment.env is not None:
        env_meta["env_name"] = config.experiment.env

    envs: OrderedDict[str, Any] = OrderedDict()
    if config.experiment.rollout.enabled:
        names = [env_meta["env_name"]] + list(config.experiment.additional_envs or [])
        for env_name in names:
            env = EnvUtils.create_env_from_metadata(
                env_meta=env_meta,
                env_name=env_name,
                render=False,
                render_offscreen=config.experiment.render_video,
                use_image_obs=shape_meta["use_images"],
            )
            env = EnvUtils.wrap_env_from_config(env, config=config)
            envs[env.name] = env
            print(env)

    data_logger = DataLogger(
        str(log_dir),
        config,
        log_tb=config.experiment.logging.log_tb,
        log_wandb=config.experiment.logging.log_wandb,
    )
    model = algo_factory(
        algo_name=config.algo_name,
        config=config,
        obs_key_shapes=shape_meta["all_shapes"],
        ac_dim=shape_meta["ac_dim"],
        device=device,
    )
    with open(run_dir / "config.json", "w") as f:
        json.dump(config, f, indent=4)
    if state is None:
        print("\n============= Model Summary =============")
        print(model)

    trainset, validset = TrainUtils.load_data_for_training(
        config, obs_keys=shape_meta["all_obs_keys"]
    )
    train_sampler = trainset.get_dataset_sampler()
    print(trainset)
    obs_normalization_stats = None
    if config.train.hdf5_normalize_obs:
        obs_normalization_stats = trainset.get_obs_normalization_stats()

    def loader(dataset, sampler, workers: int):
        return DataLoader(
            dataset=dataset,
            sampler=sampler,
            batch_size=config.train.batch_size,
            shuffle=(sampler is None),
            num_workers=workers,
            drop_last=True,
        )

    train_loader = loader(trainset, train_sampler, config.train.num_data_workers)
    valid_loader = None
    if config.experiment.validate:
        # robomimic caps the validation loader at one worker
        valid_loader = loader(
            validset, validset.get_dataset_sampler(), min(config.train.num_data_workers, 1)
        )

    if state is None:
        curve: list[dict[str, Any]] = []
        best_valid_loss = None
        best_return = {k: -np.inf for k in envs} if config.experiment.rollout.enabled else None
        best_success_rate = {k: -1.0 for k in envs} if config.experiment.rollout.enabled else None
    else:
        model.deserialize(state["nets"])
        _load_state_dicts(model.optimizers, state["optimizers"])
        _load_state_dicts(model.lr_schedulers, state["lr_schedulers"])
        _set_rng_state(state["rng"])
        _restore_env_seeds(envs, state["env_seeds"])
        curve = list(state["curve"])
        best_valid_loss = state["best_valid_loss"]
        best_return = state["best_return"]
        best_success_rate = state["best_success_rate"]
    last_ckpt_time = time.time()

    def save_state(epoch: int) -> None:
        elapsed = elapsed_before + time.time() - started
        payload = {
            "version": RESUME_VERSION,
            "fingerprint": config_fingerprint,
            "epoch": epoch,
            "nets": model.serialize(),
            "optimizers": _state_dicts(model.optimizers),
            "lr_schedulers": _state_dicts(model.lr_schedulers),
            "rng": _rng_state(),
            "env_seeds": _env_seeds(envs),
            "curve": curve,
            "best_valid_loss": best_valid_loss,
            "best_return": best_return,
            "best_success_rate": best_success_rate,
            "run_dir": str(run_dir),
            "elapsed_s": elapsed,
        }
        summary = {
            "epoch": epoch,
            "num_epochs": int(config.train.num_epochs),
            "run_dir": str(run_dir),
            "elapsed_s": elapsed,
            "success_rates": {
                str(e["epoch"]): e.get("Success_Rate") for e in curve if "Success_Rate" in e
            },
            "saved_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        }
        _save_atomic(payload, base / RESUME_FILE, summary)

    train_steps = config.experiment.epoch_every_n_steps
    valid_steps = config.experiment.validation_epoch_every_n_steps
    for epoch in range(start_epoch + 1, int(config.train.num_epochs) + 1):
        step_log = TrainUtils.run_epoch(
            model=model,
            data_loader=train_loader,
            epoch=epoch,
            num_steps=train_steps,
            obs_normalization_stats=obs_normalization_stats,
        )
        model.on_epoch_end(epoch)
        ckpt_name = f"model_epoch_{epoch}"
        should_save = False
        ckpt_reason = None
        save = config.experiment.save
        if save.enabled:
            time_check = (
                save.every_n_seconds is not None
                and time.time() - last_ckpt_time > save.every_n_seconds
            )
            epoch_check = save.every_n_epochs is not None and epoch % save.every_n_epochs == 0
            should_save = time_check or epoch_check or epoch in save.epochs
        if should_save:
            last_ckpt_time = time.time()
            ckpt_reason = "time"
        print(f"Train Epoch {epoch}")
        print(json.dumps(step_log, sort_keys=True, indent=4))
        _record_step_log(data_logger, step_log, "Train", epoch)

        if valid_loader is not None:
            with torch.no_grad():
                step_log = TrainUtils.run_epoch(
                    model=model,
                    data_loader=valid_loader,
                    epoch=epoch,
                    validate=True,
                    num_steps=valid_steps,
                )
            _record_step_log(data_logger, step_log, "Valid", epoch)
            print(f"Validation Epoch {epoch}")
            print(json.dumps(step_log, sort_keys=True, indent=4))
            if "Loss" in step_log and (
                best_valid_loss is None or step_log["Loss"] <= best_valid_loss
            ):
                best_valid_loss = step_log["Loss"]
                if save.enabled and save.on_best_validation:
                    ckpt_name += f"_best_validation_{best_valid_loss}"
                    should_save = True
                    ckpt_reason = "valid" if ckpt_reason is None else ckpt_reason

        rollout = config.experiment.rollout
        video_paths = None
        rollout_due = epoch % rollout.rate == 0 or (should_save and ckpt_reason == "time")
        if rollout.enabled and epoch > rollout.warmstart and rollout_due:
            policy = RolloutPolicy(model, obs_normalization_stats=obs_normalization_stats)
            logs, video_paths = rollout_with_stats(
                policy=policy,
                envs=envs,
                horizon=rollout.horizon,
                use_goals=config.use_goals,
                num_episodes=rollout.n,
                render=False,
                video_dir=str(video_dir) if config.experiment.render_video else None,
                epoch=epoch,
                video_skip=config.experiment.get("video_skip", 5),
                terminate_on_success=rollout.terminate_on_success,
                batch_size=rollout_batch,
            )
            for env_name, stats in logs.items():
                for k, v in stats.items():
                    if k.startswith("Time_"):
                        data_logger.record(f"Timing_Stats/Rollout_{env_name}_{k[5:]}", v, epoch)
                    else:
                        data_logger.record(f"Rollout/{k}/{env_name}", v, epoch, log_stats=True)
                print(f"\nEpoch {epoch} Rollouts took {stats['time']}s (avg) with results:")
                print(f"Env: {env_name}")
                print(json.dumps(stats, sort_keys=True, indent=4))
                entry: dict[str, Any] = {"epoch": epoch, "env": env_name, "episodes": rollout.n}
                numbers = {k: _number(v) for k, v in stats.items()}
                entry.update({k: v for k, v in numbers.items() if v is not None})
                entry["wall_s"] = elapsed_before + time.time() - started
                curve.append(entry)
                if on_rollouts is not None:
                    on_rollouts(entry)
            updated = TrainUtils.should_save_from_rollout_logs(
                all_rollout_logs=logs,
                best_return=best_return,
                best_success_rate=best_success_rate,
                epoch_ckpt_name=ckpt_name,
                save_on_best_rollout_return=save.on_best_rollout_return,
                save_on_best_rollout_success_rate=save.on_best_rollout_success_rate,
            )
            best_return = updated["best_return"]
            best_success_rate = updated["best_success_rate"]
            ckpt_name = updated["epoch_ckpt_name"]
            should_save = (save.enabled and updated["should_save_ckpt"]) or should_save
            if updated["ckpt_reason"] is not None:
                ckpt_reason = updated["ckpt_reason"]

        keep_video = (should_save and ckpt_reason != "valid") or config.experiment.keep_all_videos
        if video_paths is not None and not keep_video:
            for path in video_paths.values():
                os.remove(path)
        if should_save:
            TrainUtils.save_model(
                model=model,
                config=config,
                env_meta=env_meta,
                shape_meta=shape_meta,
                ckpt_path=str(ckpt_dir / f"{ckpt_name}.pth"),
                obs_normalization_stats=obs_normalization_stats,
            )
        memory_mb = int(psutil.Process(os.getpid()).memory_info().rss / 1e6)
        data_logger.record("System/RAM Usage (MB)", memory_mb, epoch)
        print(f"\nEpoch {epoch} Memory Usage: {memory_mb} MB\n")
        save_state(epoch)

    data_logger.close()
    return {
        "curve": curve,
        "run_dir": str(run_dir),
        "resumed_from_epoch": start_epoch,
        "elapsed_s": elapsed_before + time.time() - started,
        "epochs": max(start_epoch, int(config.train.num_epochs)),
    }
