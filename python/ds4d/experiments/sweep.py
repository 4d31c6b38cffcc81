"""The sweep: every cell is one Ray task that trains with robomimic's training loop (rollouts in
ds4d; ``ds4d.robomimic.loop``, which resumes) and returns its learning curve; the driver writes
one JSON file per finished cell (atomically, ``OUT/cells/<row>/<algo>/seed<N>.json``) and the
report after each one. A cell with a result file is never run again, and a cell stopped part
way continues from its last finished epoch, so an interrupted sweep resumes where it stopped.

Without an address Ray starts on this machine (``num_cpus`` workers at once); with one the
same command runs on an existing cluster (``ray start --head`` on one machine, ``ray start
--address`` on the others), whose workers must see the same paths (datasets, ``OUT``) and
have ds4d installed. Each task asks for one CPU, and a GPU share when the cluster has GPUs
(robomimic then trains on CUDA).
"""

from __future__ import annotations

import datetime
import json
import os
import signal
import socket
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from ds4d.experiments.cells import BUDGETS, Budget, Cell, cell_config, plan_cells
from ds4d.experiments.datasets import current_env_version, load_manifests
from ds4d.robomimic.loop import move_aside
from ds4d.robomimic.rollouts import DEFAULT_ROLLOUT_BATCH

#: Torch threads per cell (the sweep runs cells side by side; robomimic's own train() asks for 2).
THREADS_PER_CELL = 1


def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """Writes ``payload`` to ``path`` through a temporary file and a rename (readers see the
    old file or the whole new one, never a part)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as f:
        json.dump(payload, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def result_path(out: Path, cell: Cell) -> Path:
    return out / "cells" / f"{cell.key}.json"


def run_cell(payload: dict[str, Any]) -> dict[str, Any]:
    """Trains one cell (in a Ray worker of its own) with robomimic's training loop made
    resumable (``ds4d.robomimic.loop``): a cell stopped part way (an interrupted sweep, a lost
    worker, a session that ended) continues from its last finished epoch when the sweep runs
    again. Returns its result: the per-epoch rollout statistics as robomimic computes them
    (``TrainUtils.rollout_with_stats``), the best and last success rate, times (over every
    attempt) and where the run is."""
    import robomimic.utils.torch_utils as TorchUtils
    import torch

    import ds4d
    from ds4d.robomimic.loop import train

    threads = int(payload.get("threads", THREADS_PER_CELL))
    rollout_batch = int(payload.get("rollout_batch", DEFAULT_ROLLOUT_BATCH))
    torch.set_num_threads(threads)
    cell = Cell(**payload["cell"])
    budget = (
        BUDGETS[payload["budget"]]
        if isinstance(payload["budget"], str)
        else Budget(**payload["budget"])
    )
    runs_dir = Path(payload["out"]) / "runs"
    config = cell_config(cell, payload["dataset_path"], str(runs_dir), budget)
    device = TorchUtils.get_torch_device(try_to_use_cuda=config.train.cuda)
    run = train(config, device, rollout_batch=rollout_batch)
    curve = run["curve"]
    successes = [e["Success_Rate"] for e in curve if "Success_Rate" in e]
    run_dir = Path(run["run_dir"])
    best = max(range(len(successes)), key=lambda i: successes[i]) if successes else None
    return {
        "cell": cell.to_dict(),
        "key": cell.key,
        "row": cell.row,
        "budget": budget.name,
        "budget_label": budget.label(),
        "dataset_path": payload["dataset_path"],
        "dataset_source": payload.get("dataset_source"),
        "dataset_demos": payload.get("dataset_demos"),
        "dataset_spec": payload.get("dataset_spec"),
        "env_version": ds4d.env_version(),
        "curve": curve,
        "success_max": max(successes) if successes else None,
        "success_last": successes[-1] if successes else None,
        "best_epoch": curve[best]["epoch"] if best is not None else None,
        "num_epochs": int(config.train.num_epochs),
        "resumed_from_epoch": run["resumed_from_epoch"],
        "epoch_every_n_steps": int(config.experiment.epoch_every_n_steps),
        "batch_size": int(config.train.batch_size),
        "rollout_n": int(config.experiment.rollout.n),
        "rollout_horizon": int(config.experiment.rollout.horizon),
        "rollout_rate": int(config.experiment.rollout.rate),
        "wall_s": run["elapsed_s"],
        # Time_Episode: all of an evaluation's episodes, in minutes (robomimic's unit)
        "rollout_s": float(sum(60.0 * e.get("Time_Episode", 0.0) for e in curve)),
        "run_dir": str(run_dir),
        "log": str(run_dir / "logs" / "log.txt"),
        "host": socket.gethostname(),
        "device": "cuda" if torch.cuda.is_available() else "cpu",
        "torch_threads": threads,
        # evaluation episodes per policy call (ds4d.robomimic.rollouts; 1: robomimic's loop)
        "rollout_batch": rollout_batch,
        "finished_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def load_results(out: Path) -> list[dict[str, Any]]:
    """Every finished cell's result under ``OUT/cells``."""
    results = []
    for path in sorted((out / "cells").rglob("seed*.json")):
        try:
            results.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    return results


def _check_budget(out: Path, budget: Budget) -> None:
    """One output folder holds one budget's cells (so a table never mixes them)."""
    marker = out / "sweep.json"
    if marker.exists():
        previous = json.loads(marker.read_text()).get("budget")
        if previous != budget.name:
            raise SystemExit(
                f"{out} holds a sweep at budget {previous!r}; use another --out for "
                f"budget {budget.name!r}"
            )
    else:
        write_json_atomic(marker, {"budget": budget.name, "label": budget.label()})


def run_sweep(
    out: Path,
    datasets_dir: Path,
    budget: Budget,
    address: str | None = None,
    only: list[str] | tuple[str, ...] = (),
    seeds: int = 3,
    num_cpus: int | None = None,
    gpus_per_cell: float | None = None,
    echo=print,
    threads_per_cell: int = THREADS_PER_CELL,
    rollout_batch: int = DEFAULT_ROLLOUT_BATCH,
) -> int:
    """Runs every cell that has no result yet, writes the report; returns the number of cells
    that failed (their errors in ``OUT/failed/``). Each cell gets ``threads_per_cell`` torch
    threads and as many of Ray's CPUs, and rolls ``rollout_batch`` evaluation episodes out at a
    time."""
    from ds4d.experiments.report import write_report

    if threads_per_cell < 1:
        raise SystemExit(f"--threads-per-cell must be at least 1, not {threads_per_cell}")
    if rollout_batch < 1:
        raise SystemExit(f"--rollout-batch must be at least 1, not {rollout_batch}")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    _check_budget(out, budget)
    manifests = load_manifests(Path(datasets_dir))
    if not manifests:
        raise SystemExit(
            f"no complete datasets in {datasets_dir}: run python -m ds4d.experiments datasets "
            f"--out {datasets_dir}"
        )
    by_name = {m["spec"]["name"]: m for m in manifests}
    cells = plan_cells(manifests, seeds=seeds, only=only)
    unmatched = [p for p in only if not any(c.matches([p]) for c in cells)]
    if unmatched:
        # a cell is planned only over the datasets present: say so rather than skip it
        echo(
            f"table2: --only {' '.join(unmatched)} names no cell of the datasets in "
            f"{datasets_dir} ({', '.join(sorted(by_name))}); make a missing one with python -m "
            f"ds4d.experiments datasets --out {datasets_dir} --only NAME"
        )
    for cell in cells:
        _set_aside_if_stale(out, cell, by_name[cell.dataset], echo)
    pending = [c for c in cells if not result_path(out, c).exists()]
    current = current_env_version()
    stale = sorted({c.dataset for c in pending if by_name[c.dataset].get("env_version") != current})
    if stale:
        raise SystemExit(
            f"datasets recorded by another ds4d than the installed {current} (rollouts would "
            f"run in a different simulator): {', '.join(stale)}; regenerate them with python -m "
            f"ds4d.experiments datasets --out {datasets_dir}"
        )
    echo(
        f"table2: {len(cells)} cells, {len(cells) - len(pending)} finished before, "
        f"{len(pending)} to run; {budget.label()}"
    )
    failures = 0
    if pending:
        failures = _run_on_ray(
            out,
            pending,
            by_name,
            budget,
            address,
            num_cpus,
            gpus_per_cell,
            echo,
            threads_per_cell,
            rollout_batch,
        )
    paths = write_report(out, budget)
    echo(f"report: {', '.join(str(p) for p in paths)}")
    return failures


def _set_aside_if_stale(out: Path, cell: Cell, manifest: dict[str, Any], echo=print) -> None:
    """A finished cell trained on another version of its dataset (its spec: source, demos,
    seed, expert revision, noise, gripper rule) is not a result of this one: its file moves to
    ``OUT/stale/`` (kept, out of the report) and the cell runs again. Cells written before
    results carried their dataset's spec are kept as they are."""
    path = result_path(out, cell)
    if not path.exists():
        return
    try:
        stored = json.loads(path.read_text()).get("dataset_spec")
    except (OSError, json.JSONDecodeError):
        return
    if stored is None or stored == manifest.get("spec"):
        return
    stamp = time.strftime("%Y%m%d%H%M%S", time.localtime(path.stat().st_mtime))
    aside = out / "stale" / f"{cell.key}.{stamp}.json"
    aside.parent.mkdir(parents=True, exist_ok=True)
    path.rename(aside)
    changed = sorted(
        k for k in set(stored) | set(manifest["spec"]) if stored.get(k) != manifest["spec"].get(k)
    )
    # its robomimic folder (and resume state) is the old dataset's: kept beside, not resumed
    run = out / "runs" / cell.run_name
    if run.exists():
        move_aside(run)
    echo(
        f"{cell.key}: trained on another version of {cell.dataset} ({', '.join(changed)} "
        f"differ): moved to {aside}, runs again"
    )


def _run_on_ray(
    out: Path,
    pending: list[Cell],
    manifests: dict[str, dict[str, Any]],
    budget: Budget,
    address: str | None,
    num_cpus: int | None,
    gpus_per_cell: float | None,
    echo,
    threads: int = THREADS_PER_CELL,
    rollout_batch: int = DEFAULT_ROLLOUT_BATCH,
) -> int:
    import ray

    from ds4d.experiments.report import write_report

    env_vars = {"OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    if address:
        ray.init(address=address, runtime_env={"env_vars": env_vars}, log_to_driver=False)
    else:
        # Ray runs task workers at nice 15; next to a build that starves the cells (measured:
        # 15 s per Lift rollout episode). The cells are the job here: nice 0.
        os.environ.setdefault("RAY_worker_niceness", "0")
        # a local cluster on loopback only: no listener of Ray's is reachable from the LAN
        ray.init(
            # at least one cell's threads, or nothing could be scheduled
            num_cpus=max(num_cpus or os.cpu_count() or 1, threads),
            _node_ip_address="127.0.0.1",
            include_dashboard=False,
            log_to_driver=False,
            object_store_memory=200 * 1024**2,
            runtime_env={"env_vars": env_vars},
        )
    # SIGTERM (`kill PID`: the way to stop a sweep started in the background, where the shell
    # has it ignore SIGINT) ends it as Ctrl-C does: the cells cancelled and named, exit 130.
    # Installed after ray.init, whose own handler would abort the driver instead.
    in_main_thread = threading.current_thread() is threading.main_thread()
    if in_main_thread:  # (Python takes signal handlers in the main thread only)
        previous_sigterm = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    try:
        cluster_gpus = float(ray.cluster_resources().get("GPU", 0.0))
        # a fresh worker process per cell (robomimic keeps global observation state)
        remote = ray.remote(max_calls=1)(run_cell)
        refs = {}
        for cell in pending:
            manifest = manifests[cell.dataset]
            gpus = gpus_per_cell
            if gpus is None:
                gpus = (1.0 if cell.obs == "image" else 0.25) if cluster_gpus > 0 else 0.0
            payload = {
                "cell": cell.to_dict(),
                "budget": budget.name if budget.name in BUDGETS else _budget_dict(budget),
                "out": str(out),
                "dataset_path": manifest["path"],
                "dataset_source": manifest.get("source"),
                "dataset_demos": manifest.get("demos"),
                "dataset_spec": manifest.get("spec"),
                "threads": threads,
                "rollout_batch": rollout_batch,
            }
            ref = remote.options(num_cpus=threads, num_gpus=gpus).remote(payload)
            refs[ref] = cell
        done = failures = 0
        while refs:
            try:
                ready, _ = ray.wait(list(refs), num_returns=1)
            except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (the handler above turns it into one)
                _cancel(refs, echo)
                raise
            for ref in ready:
                cell = refs.pop(ref)
                done += 1
                try:
                    result = ray.get(ref)
                except Exception as error:  # a cell's failure must not stop the others
                    failures += 1
                    failed = out / "failed" / f"{cell.key}.txt"
                    failed.parent.mkdir(parents=True, exist_ok=True)
                    failed.write_text("".join(traceback.format_exception(error)))
                    echo(f"[{done}/{len(pending)}] {cell.key}: FAILED ({failed})")
                    continue
                write_json_atomic(result_path(out, cell), result)
                (out / "failed" / f"{cell.key}.txt").unlink(missing_ok=True)
                best, last = result["success_max"], result["success_last"]
                echo(
                    f"[{done}/{len(pending)}] {cell.key}: success {_pct(best)} best, "
                    f"{_pct(last)} last ({result['num_epochs']} epochs, "
                    f"{result['wall_s']:.0f} s)"
                )
                write_report(out, budget)
        return failures
    finally:
        ray.shutdown()
        if in_main_thread and previous_sigterm is not None:  # None: installed outside Python
            signal.signal(signal.SIGTERM, previous_sigterm)


def _raise_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _cancel(refs: dict, echo) -> None:
    """Cancels the sweep's unfinished cells (``ray.cancel``, on a cluster too) and names them.
    Each resumes from its last finished epoch when the sweep runs again."""
    import ray

    for ref in refs:
        try:
            ray.cancel(ref, force=True)
        except Exception:  # already finished or gone: nothing to stop
            pass
    running = ", ".join(sorted(cell.key for cell in refs.values()))
    echo(
        f"interrupted: {len(refs)} unfinished cell(s) stopped ({running}); each resumes "
        "from its last finished epoch when the sweep runs again"
    )


def _budget_dict(budget: Budget) -> dict[str, Any]:
    return {"name": budget.name, "description": budget.description, "overrides": budget.overrides}


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f}%"
