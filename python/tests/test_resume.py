"""The resumable training loop (``ds4d.robomimic.loop``, ``python -m ds4d.robomimic.train
--resumable``): a run killed with SIGKILL part way and started again finishes with the same
weights and the same evaluation results as one that was never stopped (BC, BC-RNN and BCQ with
the Table 2 cells' robomimic settings); a finished run continues when asked for more epochs, in
place or copied into another output folder; a resume state from another config is not used
(the old folder is kept aside)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("robomimic")
pytest.importorskip("ds4d._ds4d")

import torch  # noqa: E402

from ds4d.experiments.cells import Budget, Cell, cell_config  # noqa: E402
from ds4d.robomimic.loop import RESUME_FILE  # noqa: E402

EPOCHS = 6


def _budget(epochs: int) -> Budget:
    return Budget(
        "resume-test",
        "test",
        {
            "lowdim": {
                "*": {
                    "train": {"num_epochs": epochs, "batch_size": 16, "num_data_workers": 0},
                    "experiment": {
                        "epoch_every_n_steps": 6,
                        "validation_epoch_every_n_steps": 2,
                        "rollout": {"n": 2, "horizon": 25, "rate": 2},
                        "save": {"every_n_epochs": 2},
                    },
                }
            }
        },
    )


def _config_file(tmp: Path, dataset: Path, algo: str, runs: Path, epochs: int = EPOCHS) -> Path:
    cell = Cell("lift-scripted", "lift", "scripted", "lowdim", algo, 1)
    config = cell_config(cell, str(dataset), str(runs), _budget(epochs))
    with config.values_unlocked():
        config.train.cuda = False
    path = tmp / f"{algo}-{runs.name}-{epochs}.json"
    path.write_text(config.dump())
    return path


def _env() -> dict[str, str]:
    return dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def _launch(config: Path) -> list[str]:
    return [sys.executable, "-m", "ds4d.robomimic.train", "--config", str(config), "--resumable"]


def _train(config: Path) -> str:
    proc = subprocess.run(_launch(config), capture_output=True, text=True, env=_env(), timeout=600)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    return log


def _summary(base: Path) -> dict:
    return json.loads((base / "resume.json").read_text())


def _final_weights(base: Path) -> dict[str, torch.Tensor]:
    state = torch.load(base / RESUME_FILE, map_location="cpu", weights_only=False)
    return state["nets"]


@pytest.mark.parametrize("algo", ["bc", "bc_rnn", "bcq"])
def test_a_killed_run_resumes_to_the_same_weights_and_results(tmp_path, lift_low_dim, algo):
    name = f"lift-scripted-lowdim_{algo}_seed1"
    # the run never stopped
    straight_runs = tmp_path / "straight"
    _train(_config_file(tmp_path, lift_low_dim, algo, straight_runs))
    straight = straight_runs / name
    assert _summary(straight)["epoch"] == EPOCHS

    # the same config, killed (SIGKILL) once its third epoch is saved, then started again
    killed_runs = tmp_path / "killed"
    config = _config_file(tmp_path, lift_low_dim, algo, killed_runs)
    base = killed_runs / name
    proc = subprocess.Popen(
        _launch(config), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env()
    )
    deadline = time.time() + 300
    killed_at = None
    while time.time() < deadline and proc.poll() is None:
        try:
            epoch = _summary(base)["epoch"]
        except (OSError, json.JSONDecodeError, KeyError):
            epoch = 0
        if epoch >= 3:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            killed_at = epoch
            break
        time.sleep(0.01)
    assert killed_at is not None, "the run ended before it could be killed"
    assert killed_at < EPOCHS, f"killed only after the last epoch ({killed_at})"
    log = _train(config)
    assert f"resumed after epoch {killed_at}" in log, log[-3000:]
    assert _summary(base)["epoch"] == EPOCHS
    # one run folder, its log holding both attempts
    run_dirs = [p for p in base.iterdir() if p.is_dir()]
    assert len(run_dirs) == 1, run_dirs
    text = (run_dirs[0] / "logs" / "log.txt").read_text()
    assert f"Resumed after epoch {killed_at}" in text

    # the same batches, episodes and updates: the same weights and success rates
    a, b = _final_weights(straight), _final_weights(base)
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), f"{algo}: {key} differs after resuming"
    curve_a = torch.load(straight / RESUME_FILE, weights_only=False)["curve"]
    curve_b = torch.load(base / RESUME_FILE, weights_only=False)["curve"]
    assert [e["epoch"] for e in curve_a] == [2, 4, 6]
    for x, y in zip(curve_a, curve_b, strict=True):
        assert (x["epoch"], x["Success_Rate"], x["Return"], x["Horizon"]) == (
            y["epoch"],
            y["Success_Rate"],
            y["Return"],
            y["Horizon"],
        )
    # the checkpoints robomimic's eval reads were written at every second epoch
    models = sorted(p.name for p in (run_dirs[0] / "models").glob("*.pth"))
    assert any("epoch_6" in m for m in models), models


def test_more_epochs_continue_a_finished_run_and_another_config_starts_over(tmp_path, lift_low_dim):
    runs = tmp_path / "runs"
    name = "lift-scripted-lowdim_bc_seed1"
    _train(_config_file(tmp_path, lift_low_dim, "bc", runs, epochs=4))
    base = runs / name
    first_dir = Path(_summary(base)["run_dir"])
    # asked for 8 epochs: continues after epoch 4 in the same folder
    log = _train(_config_file(tmp_path, lift_low_dim, "bc", runs, epochs=8))
    assert "resumed after epoch 4" in log
    summary = _summary(base)
    assert summary["epoch"] == 8 and Path(summary["run_dir"]) == first_dir
    assert sorted(summary["success_rates"], key=int) == ["2", "4", "6", "8"]
    # the same run asked again: nothing left to train, the same state
    before = (base / RESUME_FILE).read_bytes()
    log = _train(_config_file(tmp_path, lift_low_dim, "bc", runs, epochs=8))
    assert "resumed after epoch 8" in log
    assert (base / RESUME_FILE).read_bytes() == before
    # the run's folder copied into another sweep's runs/ continues there, the original untouched
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copytree(base, elsewhere / name)
    log = _train(_config_file(tmp_path, lift_low_dim, "bc", elsewhere, epochs=10))
    assert "resumed after epoch 8" in log
    moved = _summary(elsewhere / name)
    assert moved["epoch"] == 10 and Path(moved["run_dir"]).parent == elsewhere / name
    assert (base / RESUME_FILE).read_bytes() == before
    # another config (here a larger batch) does not use that state: a fresh run, the old kept
    other = json.loads(_config_file(tmp_path, lift_low_dim, "bc", runs, epochs=2).read_text())
    other["train"]["batch_size"] = 32
    other_path = tmp_path / "other.json"
    other_path.write_text(json.dumps(other))
    log = _train(other_path)
    assert "its resume state is another config's or dataset's; starting over" in log
    assert "resumed after" not in log
    assert _summary(base)["epoch"] == 2
    kept = sorted(p.name for p in runs.iterdir() if p.name.startswith(f"{name}.before-"))
    assert len(kept) == 1, sorted(p.name for p in runs.iterdir())
    assert _summary(runs / kept[0])["epoch"] == 8
