"""Shared fixtures: the ds4d binary (the workspace's release build, or $DS4D_BIN) and small
datasets it records, made once per test session."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def ds4d_bin() -> Path:
    path = Path(os.environ.get("DS4D_BIN", REPO / "target" / "release" / "ds4d"))
    if not path.exists():
        pytest.fail(f"the ds4d binary is missing at {path}: run `cargo build --release`")
    return path


def record(out: Path, task: str, episodes: int, seed: int, images: bool) -> Path:
    """``ds4d record`` with the scripted expert; returns the dataset path."""
    args = [str(ds4d_bin()), "record", "--task", task, "--policy", "scripted"]
    args += ["--episodes", str(episodes), "--seed", str(seed), "--out", str(out)]
    if images:
        args += ["--images"]
    subprocess.run(args, check=True, capture_output=True, text=True)
    return out


@pytest.fixture(scope="session")
def lift_images(tmp_path_factory) -> Path:
    """Three scripted Lift demos (seeds 0-2) with agentview and eye-in-hand images, 84x84."""
    out = tmp_path_factory.mktemp("lift_images") / "lift_images.hdf5"
    return record(out, "lift", 3, 0, images=True)


@pytest.fixture(scope="session")
def lift_low_dim(tmp_path_factory) -> Path:
    """Twelve scripted low-dim Lift demos (seeds 100-111)."""
    out = tmp_path_factory.mktemp("lift_low_dim") / "lift.hdf5"
    return record(out, "lift", 12, 100, images=False)
