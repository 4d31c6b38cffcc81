"""The Table 2 experiment (``ds4d.experiments``): datasets with robomimic's masks, the cells'
robomimic configs (the paper's settings), a smoke-budget sweep through a local Ray on a tiny
scripted Lift dataset (every cell file, table2.md/csv and the figures appear; a second run
reuses the finished cells and reruns only a missing one), the same command on a Ray cluster
started beforehand (``--address``), the figures read back."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DS4D_BIN = os.environ.get("DS4D_BIN") or str(REPO / "target" / "release" / "ds4d")

pytest.importorskip("robomimic")
pytest.importorskip("ray")
pytest.importorskip("ds4d._ds4d")

from ds4d.experiments import BUDGETS, Cell, cell_config, plan_cells  # noqa: E402
from ds4d.experiments.datasets import (  # noqa: E402
    REQUIRED_MASKS,
    _spec_dict,
    all_specs,
    check_dataset,
    load_manifest,
    operators_for,
    study_toml,
)
from ds4d.experiments.report import write_report  # noqa: E402

needs_binary = pytest.mark.skipif(
    not Path(DS4D_BIN).is_file(), reason=f"no ds4d binary at {DS4D_BIN} (set DS4D_BIN)"
)

# the sweep of the test: low-dim BC, BC-RNN on the 20% subset, BCQ, and image BC (two rounds
# of two cells on a 2-core machine)
SWEEP_ONLY = ["lift-scripted-lowdim/bc", "lift-scripted-lowdim/bcq", "lift-lowdim-20pct/bc_rnn"]
SWEEP_ONLY += ["lift-image/bc"]
SWEEP_CELLS = {
    "lift-scripted-lowdim/bc/seed1",
    "lift-scripted-lowdim/bcq/seed1",
    "lift-scripted-lowdim-20pct/bc_rnn/seed1",
    "lift-scripted-image/bc/seed1",
}


def _run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    """``python -m ds4d.experiments ARGS``, its exit status left to the caller."""
    env = dict(os.environ, DS4D_BIN=DS4D_BIN, PYTHONUNBUFFERED="1")
    return subprocess.run(
        [sys.executable, "-m", "ds4d.experiments", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    proc = _run(*args, timeout=timeout)
    assert proc.returncode == 0, f"{args}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


def _manifest(name: str, task: str, source: str, images: bool = True) -> dict:
    return {
        "spec": {"name": name, "task": task, "source": source, "images": images},
        "path": f"/data/{name}.hdf5",
    }


def test_specs_cover_the_paper_datasets():
    specs = {s.name: s for s in all_specs()}
    assert set(specs) == {
        f"{t}-{s}" for t in ("lift", "can", "square") for s in ("scripted", "operators")
    }
    assert specs["lift-operators"].demos == 238 and len(specs["lift-operators"].operators) == 7
    assert specs["can-operators"].demos == 70 and len(specs["can-operators"].operators) == 7
    assert specs["square-operators"].demos == 200 and len(specs["square-operators"].operators) == 8
    assert all(s.demos == 200 for s in specs.values() if s.source == "scripted")
    # the expert's revision is part of a scripted spec: the can's expert changed at 2 and 3
    assert specs["can-scripted"].expert_revision == 3 and specs["lift-scripted"].expert_revision
    # the simulated operators' plan revisions: Lift's first plan, the can's first (stop 26),
    # the square nut's first (stop 40)
    assert specs["lift-operators"].expert_revision == 0
    assert specs["can-operators"].expert_revision == 1
    assert specs["square-operators"].expert_revision == 1
    # noise on the expert's actions (none by default) is part of a scripted spec and of its
    # description
    noisy = {s.name: s for s in all_specs(action_noise=0.1, gripper_action="target")}
    assert noisy["can-scripted"].action_noise == 0.1 and specs["can-scripted"].action_noise == 0
    assert noisy["can-scripted"].describe_source() == "scripted expert (action noise 0.1)"
    assert noisy["can-operators"].action_noise == 0
    # the datasets record robosuite's sign gripper actions by default (the expert's openings and
    # the operators' pinch as its grasp toggle), and their study file asks for it
    assert specs["can-scripted"].gripper_action == "robosuite"
    assert specs["can-scripted"].describe_source() == "scripted expert (robosuite's gripper rule)"
    assert specs["can-operators"].gripper_action == "robosuite"
    assert "robosuite's gripper rule" in specs["can-operators"].describe_source()
    assert 'gripper_action = "robosuite"' in study_toml(specs["can-operators"])
    assert noisy["can-scripted"].gripper_action == "target"
    assert 'gripper_action = "target"' in study_toml(noisy["can-operators"])
    with pytest.raises(ValueError, match="gripper_action"):
        all_specs(gripper_action="sign")
    # the operators' datasets take the master's target once a control step (robosuite's way:
    # their actions replay them); a scripted spec has no master and keeps the keys it had
    assert specs["lift-operators"].master_goal == "per-control-step"
    assert 'master_goal = "per-control-step"' in study_toml(specs["lift-operators"])
    assert "one action a control step" in specs["lift-operators"].describe_source()
    assert "master_goal" not in _spec_dict(specs["lift-scripted"])
    assert _spec_dict(specs["lift-operators"])["master_goal"] == "per-control-step"
    assert len(operators_for(11)) == 6
    toml = study_toml(specs["lift-operators"])
    assert toml.count("[[operators]]") == 7 and "trials_per_cell = 34" in toml
    assert 'kind = "mtm"' in toml and 'name = "lift"' in toml


def test_plan_covers_datasets_algorithms_seeds_and_subsets():
    manifests = [
        _manifest("lift-scripted", "lift", "scripted"),
        _manifest("square-scripted", "nut_assembly_square", "scripted", images=False),
    ]
    cells = plan_cells(manifests, seeds=3)
    keys = [c.key for c in cells]
    assert len(keys) == len(set(keys))
    # lift: 2 obs x (3 algos + 2 subsets x BC-RNN) x 3 seeds; square: low-dim 3 algos x 3 seeds
    assert len(cells) == 2 * (3 + 2) * 3 + 3 * 3
    assert "lift-scripted-lowdim-20pct/bc_rnn/seed2" in keys
    assert "square-scripted-image/bc/seed1" not in keys
    # low-dim first, Lift first; images last
    assert cells[0].obs == "lowdim" and cells[0].task == "lift"
    assert all(c.obs == "image" for c in cells[-15:])
    only = plan_cells(manifests, seeds=2, only=["lift-lowdim/bc_rnn"])
    assert {c.key for c in only} == {
        "lift-scripted-lowdim/bc_rnn/seed1",
        "lift-scripted-lowdim/bc_rnn/seed2",
    }
    assert len(plan_cells(manifests, seeds=1, only=["*-20pct"])) == 2


def test_budgets_say_what_they_are():
    assert BUDGETS["paper"].for_cell("lowdim", "bc") == {}
    quick = BUDGETS["quick"].for_cell("lowdim", "bc_rnn")
    assert quick["train"]["num_epochs"] < 2000
    assert "NOT the paper's" in BUDGETS["quick"].label()
    # long: BC-RNN trained four times longer than quick (quick's 50 epochs reach 54-64 % on
    # Lift), short enough for one 2-core session to finish a cell (its result is what persists)
    long = BUDGETS["long"].for_cell("lowdim", "bc_rnn")
    assert long["train"]["num_epochs"] == 200
    assert "NOT the paper's" in BUDGETS["long"].label()
    # extended: 600 epochs for every low-dim algorithm, over sessions (cells resume)
    for algo in ("bc", "bc_rnn", "bcq"):
        assert BUDGETS["extended"].for_cell("lowdim", algo)["train"]["num_epochs"] == 600
    assert "resumes" in BUDGETS["extended"].label()
    assert BUDGETS["smoke"].for_cell("image", "bcq")["experiment"]["rollout"]["n"] == 2


def test_cell_configs_carry_the_paper_settings(tmp_path):
    def config(algo, obs="lowdim", source="scripted", subset=None):
        cell = Cell("lift-scripted", "lift", source, obs, algo, 2, subset)
        return cell_config(cell, "/data/lift.hdf5", str(tmp_path), BUDGETS["paper"])

    # the scripted expert's data: robomimic's proficient-human settings (lr 1e-4) without GMM
    bc = config("bc")
    assert bc.algo_name == "bc" and not bc.algo.gmm.enabled and not bc.algo.rnn.enabled
    assert bc.algo.optim_params.policy.learning_rate.initial == 1e-4
    assert tuple(bc.algo.actor_layer_dims) == (1024, 1024)
    # the simulated operators' is multi-human: GMM, lr 1e-4
    bc_mh = config("bc", source="operators")
    assert bc_mh.algo.gmm.enabled and bc_mh.algo.gmm.num_modes == 5
    assert bc_mh.algo.optim_params.policy.learning_rate.initial == 1e-4
    assert bc.train.num_epochs == 2000 and bc.experiment.epoch_every_n_steps == 100
    assert bc.experiment.rollout.n == 50 and bc.experiment.rollout.horizon == 400
    assert bc.train.hdf5_filter_key == "train" and bc.train.hdf5_validation_filter_key == "valid"
    assert bc.train.seed == 2 and bc.experiment.validate
    assert list(bc.observation.modalities.obs.low_dim) == [
        "robot0_eef_pos",
        "robot0_eef_quat",
        "robot0_gripper_qpos",
        "object",
    ]
    rnn = config("bc_rnn", subset="20_percent")
    assert rnn.algo.rnn.enabled and rnn.algo.rnn.horizon == 10 and rnn.train.seq_length == 10
    assert rnn.algo.rnn.hidden_dim == 400 and not rnn.algo.gmm.enabled
    assert config("bc_rnn", source="operators").algo.gmm.enabled
    assert rnn.train.hdf5_filter_key == "20_percent_train"
    assert rnn.train.hdf5_validation_filter_key == "20_percent_valid"
    rnn_image = config("bc_rnn", obs="image")
    assert rnn_image.algo.rnn.hidden_dim == 1000
    encoder = rnn_image.observation.encoder.rgb
    assert encoder.core_kwargs.backbone_class == "ResNet18Conv"
    assert encoder.obs_randomizer_class == "CropRandomizer"
    assert list(rnn_image.observation.modalities.obs.rgb) == [
        "agentview_image",
        "robot0_eye_in_hand_image",
    ]
    assert rnn_image.train.num_epochs == 600 and rnn_image.train.batch_size == 16
    bcq = config("bcq")
    assert bcq.algo_name == "bcq" and bcq.algo.action_sampler.vae.enabled
    # ph: the VAE's beta 0.05, no actor, critic lr 1e-4 for low-dim
    assert bcq.algo.action_sampler.vae.kl_weight == 0.05 and not bcq.algo.actor.enabled
    assert bcq.algo.optim_params.critic.learning_rate.initial == 1e-4
    assert tuple(bcq.algo.critic.layer_dims) == (300, 400)
    bcq_mh = config("bcq", source="operators")
    assert tuple(bcq_mh.algo.critic.layer_dims) == (1024, 1024)
    assert bcq_mh.algo.action_sampler.vae.prior.use_gmm


def _fake_result(key: str, seed: int, values: list[float]) -> dict:
    row, algo, _ = key.split("/")
    return {
        "cell": {
            "dataset": "lift-scripted",
            "task": "lift",
            "source": "scripted",
            "obs": "lowdim",
            "algo": algo,
            "seed": seed,
            "subset": None,
        },
        "key": f"{row}/{algo}/seed{seed}",
        "row": row,
        "budget": "quick",
        "env_version": "ds4d-test",
        "dataset_demos": 200,
        "curve": [{"epoch": 10 * (i + 1), "Success_Rate": v} for i, v in enumerate(values)],
        "success_max": max(values),
        "success_last": values[-1],
        "best_epoch": 10,
        "num_epochs": 10 * len(values),
        "epoch_every_n_steps": 100,
        "rollout_n": 50,
        "rollout_horizon": 400,
        "rollout_rate": 10,
        "wall_s": 1.0,
        "device": "cpu",
    }


def test_report_tables_and_reference(tmp_path):
    for seed, values in ((1, [0.5, 1.0]), (2, [0.8, 0.9])):
        result = _fake_result("lift-scripted-lowdim/bc/seed1", seed, values)
        # the dataset's spec, as newer cells keep it: the row names the expert's revision
        result["dataset_spec"] = {"name": "lift-scripted", "expert_revision": 1}
        path = tmp_path / "cells" / "lift-scripted-lowdim" / "bc" / f"seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result))
    # a BC-RNN cell of the same dataset that describes its source (newer cells do): still the
    # same table row; no BCQ cell has run, and the row gives BCQ's reference all the same
    result = _fake_result("lift-scripted-lowdim/bc_rnn/seed1", 1, [0.2, 0.4])
    result["dataset_source"] = "scripted expert, robosuite's gripper rule"
    path = tmp_path / "cells" / "lift-scripted-lowdim" / "bc_rnn" / "seed1.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result))
    paths = write_report(tmp_path, BUDGETS["quick"])
    md = (tmp_path / "table2.md").read_text()
    assert "QUICK" in md and "NOT the paper's epochs" in md and "ds4d-test" in md
    rows = [line for line in md.splitlines() if line.startswith("| Lift (low-dim) |")]
    assert len(rows) == 1, rows
    assert "| 95.0 +- 5.0 (n=2) | 40.0 +- 0.0 (n=1) |  |" in rows[0]
    assert rows[0].count("100.0 +- 0.0 (seed paper Table 2)") == 3, rows[0]
    assert "| scripted expert, expert revision 1 |" in rows[0], rows[0]
    csv_text = (tmp_path / "table2.csv").read_text()
    assert "success_mean" in csv_text and "scripted expert" in csv_text
    assert "dataset_revision" in csv_text.splitlines()[0]
    assert any(p.suffix == ".svg" for p in paths)


def test_report_names_mixed_expert_revisions_in_one_row(tmp_path):
    # cells of one row trained on datasets an expert revision apart (a row the sweep has not
    # yet run again): the row says so instead of naming one of them
    for algo, revision in (("bc", 2), ("bcq", 3)):
        result = _fake_result(f"lift-scripted-lowdim/{algo}/seed1", 1, [0.5])
        result["dataset_spec"] = {"name": "lift-scripted", "expert_revision": revision}
        path = tmp_path / "cells" / "lift-scripted-lowdim" / algo / "seed1.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result))
    write_report(tmp_path, BUDGETS["quick"])
    md = (tmp_path / "table2.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| Lift (low-dim) |")]
    assert len(rows) == 1 and "| scripted expert, MIXED expert revisions 2, 3 |" in rows[0], rows


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A tiny scripted Lift dataset (10 demos with images) and a smoke sweep over it."""
    if not Path(DS4D_BIN).is_file():
        pytest.skip(f"no ds4d binary at {DS4D_BIN}")
    root = tmp_path_factory.mktemp("table2")
    data = root / "datasets"
    _cli("datasets", "--out", str(data), "--only", "lift-scripted", "--demos", "10")
    out = root / "out"
    first = _cli(
        "table2",
        "--out",
        str(out),
        "--datasets",
        str(data),
        "--budget",
        "smoke",
        "--seeds",
        "1",
        "--num-cpus",
        "2",
        "--only",
        *SWEEP_ONLY,
    )
    return data, out, first


@needs_binary
def test_dataset_has_robomimics_masks_and_images(sweep):
    data, _, _ = sweep
    summary = check_dataset(data / "lift-scripted.hdf5", images=True)
    assert summary["demos"] == 10
    assert set(summary["masks"]) == set(REQUIRED_MASKS)
    assert summary["masks"]["train"] + summary["masks"]["valid"] == 10
    assert summary["masks"]["20_percent"] == 2 and summary["masks"]["50_percent"] == 5
    assert "agentview_image" in summary["obs_keys"]
    assert summary["env_version"].startswith("ds4d-")
    manifest = json.loads((data / "lift-scripted.json").read_text())
    assert manifest["demos"] == 10
    # the folder's index: a run for one dataset keeps the others that are still on disk
    index = json.loads((data / "datasets.json").read_text())
    assert index["datasets"]["lift-scripted"]["demos"] == 10
    shutil.copy(data / "lift-scripted.hdf5", data / "can-scripted.hdf5")
    shutil.copy(data / "lift-scripted.json", data / "can-scripted.json")
    index["datasets"]["can-scripted"] = dict(index["datasets"]["lift-scripted"])
    index["datasets"]["can-scripted"]["path"] = str(data / "can-scripted.hdf5")
    index["datasets"]["stack-scripted"] = {"path": str(data / "gone.hdf5"), "demos": 1}
    index["unavailable"]["door-operators"] = "no operator plan"
    (data / "datasets.json").write_text(json.dumps(index))
    # complete: a second run keeps it
    again = _cli("datasets", "--out", str(data), "--only", "lift-scripted", "--demos", "10")
    assert "complete, reused" in again.stdout
    index = json.loads((data / "datasets.json").read_text())
    assert set(index["datasets"]) == {"lift-scripted", "can-scripted"}, index
    assert index["unavailable"] == {"door-operators": "no operator plan"}, index
    (data / "can-scripted.hdf5").unlink()
    (data / "can-scripted.json").unlink()
    # a dataset another ds4d recorded is not reused (its observations or physics may differ)
    spec = next(s for s in all_specs(demos=10) if s.name == "lift-scripted")
    assert load_manifest(data, spec) is not None
    other = data.parent / "other-version"
    other.mkdir()
    shutil.copy(data / "lift-scripted.hdf5", other)
    (other / "lift-scripted.json").write_text(json.dumps(dict(manifest, env_version="ds4d-0.0.0")))
    assert load_manifest(other, spec) is None
    # nor one an older scripted expert made (its demonstrations differ)
    older = dict(manifest, spec=dict(manifest["spec"], expert_revision=spec.expert_revision - 1))
    (other / "lift-scripted.json").write_text(json.dumps(older))
    assert load_manifest(other, spec) is None


@needs_binary
def test_sweep_writes_every_cell_and_the_report(sweep):
    _, out, first = sweep
    assert f"{len(SWEEP_CELLS)} to run" in first.stdout, first.stdout
    for key in SWEEP_CELLS:
        result = json.loads((out / "cells" / f"{key}.json").read_text())
        assert result["budget"] == "smoke" and result["key"] == key
        assert [e["epoch"] for e in result["curve"]] == [1, 2]
        assert all(e["episodes"] == 2 for e in result["curve"])
        assert 0.0 <= result["success_max"] <= 1.0
        assert result["env_version"].startswith("ds4d-")
        assert result["torch_threads"] == 1
        assert Path(result["log"]).is_file()
    md = (out / "table2.md").read_text()
    assert "SMOKE" in md and "NOT the paper's epochs" in md
    assert "Lift (low-dim)" in md and "20_percent" in md and "Lift (image)" in md
    csv_text = (out / "table2.csv").read_text()
    assert csv_text.count("\n") == 1 + len(SWEEP_CELLS)  # one row per (dataset, subset, algo)


@needs_binary
def test_figures_read_back(sweep):
    import matplotlib.image

    _, out, _ = sweep
    for name in ("lift-scripted-lowdim", "lift-scripted-image"):
        image = matplotlib.image.imread(out / "figures" / f"{name}.png")
        assert image.shape[0] >= 300 and image.shape[1] >= 500
        rgb = image[..., :3].reshape(-1, 3)
        assert rgb.std() > 0.05  # not blank
        assert len({tuple(p) for p in rgb[:: max(1, len(rgb) // 20000)]}) > 20
        svg = (out / "figures" / f"{name}.svg").read_text()
        assert svg.lstrip().startswith("<?xml") and "<svg" in svg


@needs_binary
def test_second_run_reuses_finished_cells(sweep):
    data, out, _ = sweep
    files = {key: out / "cells" / f"{key}.json" for key in SWEEP_CELLS}
    before = {key: path.read_text() for key, path in files.items()}
    missing = "lift-scripted-lowdim/bc/seed1"
    files[missing].unlink()  # an interrupted sweep: this cell never finished
    # a cell trained on another version of its dataset (here: another count of demos) is set
    # aside and runs again
    stale = "lift-scripted-lowdim/bcq/seed1"
    stale_result = json.loads(before[stale])
    assert stale_result["dataset_spec"]["name"] == "lift-scripted"
    stale_result["dataset_spec"]["demos"] = 999
    files[stale].write_text(json.dumps(stale_result))
    # this time one cell at a time with both threads
    again = _cli(
        "table2",
        "--out",
        str(out),
        "--datasets",
        str(data),
        "--budget",
        "smoke",
        "--seeds",
        "1",
        "--num-cpus",
        "2",
        "--threads-per-cell",
        "2",
        "--only",
        *SWEEP_ONLY,
    )
    assert f"{len(SWEEP_CELLS) - 2} finished before, 2 to run" in again.stdout, again.stdout
    assert f"{stale}: trained on another version of lift-scripted (demos differ)" in again.stdout
    assert (
        json.loads(next((out / "stale").rglob("seed1.*.json")).read_text())["dataset_spec"]["demos"]
        == 999
    )
    for key, path in files.items():
        if key not in (missing, stale):
            assert path.read_text() == before[key], f"{key} ran again"
    for key in (missing, stale):
        rerun = json.loads(files[key].read_text())
        assert rerun["finished_at"] >= json.loads(before[key])["finished_at"]
        assert rerun["dataset_spec"]["demos"] == 10
        assert rerun["torch_threads"] == 2
    # the cell whose result file was lost had finished training: its run's resume state gives
    # the same curve back without training again, from the same run folder
    lost, rerun = json.loads(before[missing]), json.loads(files[missing].read_text())
    assert rerun["resumed_from_epoch"] == 2 and rerun["run_dir"] == lost["run_dir"]
    assert [e["Success_Rate"] for e in rerun["curve"]] == [e["Success_Rate"] for e in lost["curve"]]
    # the stale cell trained afresh: its old robomimic folder (logs, checkpoints, resume state)
    # is kept beside the new one
    run_name = stale.replace("/", "_")
    kept = list((out / "runs").glob(f"{run_name}.before-*/*/logs/log.txt"))
    assert len(kept) == 1, sorted(p.name for p in (out / "runs").iterdir())
    assert json.loads(files[stale].read_text())["resumed_from_epoch"] == 0
    assert list((out / "runs" / run_name).glob("*/logs/log.txt"))
    # and a different budget is refused in the same folder
    proc = subprocess.run(
        [sys.executable, "-m", "ds4d.experiments", "table2", "--out", str(out)]
        + ["--datasets", str(data), "--budget", "quick"],
        capture_output=True,
        text=True,
        env=dict(os.environ, DS4D_BIN=DS4D_BIN),
        timeout=60,
    )
    assert proc.returncode != 0 and "budget 'smoke'" in (proc.stderr + proc.stdout)


# a Ray head in a private network namespace (only loopback: nothing of Ray's reaches the LAN)
# and PID namespace (its `ray stop` sees only that cluster, and nothing outlives the namespace)
CLUSTER_SCRIPT = """
set -e
ip link set lo up
"$RAY" start --head --port 6391 --num-cpus 1 --include-dashboard=false --disable-usage-stats \
    --temp-dir "$RAY_TMP" > "$RAY_TMP/head.log" 2>&1 || { cat "$RAY_TMP/head.log"; exit 3; }
rc=0
"$PY" -m ds4d.experiments table2 --out "$OUT" --datasets "$DATA" --budget smoke --seeds 1 \
    --address 127.0.0.1:6391 --only lift-scripted-lowdim/bc can-lowdim/bcq || rc=$?
"$RAY" stop --force > /dev/null 2>&1 || true
exit $rc
"""


@needs_binary
@pytest.mark.skipif(
    shutil.which("unshare") is None or shutil.which("ip") is None or os.geteuid() != 0,
    reason="needs unshare and ip (util-linux, iproute2) as root for private namespaces",
)
def test_sweep_runs_on_an_existing_ray_cluster(sweep, tmp_path):
    """``table2 --address``: the cells run as tasks of a cluster that ``ray start --head`` began
    beforehand (one node of one CPU, here), not of a Ray the command starts itself; an
    ``--only`` naming no cell of the datasets present is said, not skipped in silence."""
    data, _, _ = sweep
    out = tmp_path / "on-cluster"
    # Ray's socket paths must stay under the kernel's 107 characters: a short folder in /tmp
    ray_tmp = Path(tempfile.mkdtemp(prefix="ds4d-ray-", dir="/tmp"))
    env = dict(
        os.environ,
        DS4D_BIN=DS4D_BIN,
        PYTHONUNBUFFERED="1",
        RAY=str(Path(sys.executable).with_name("ray")),
        PY=sys.executable,
        RAY_TMP=str(ray_tmp),
        OUT=str(out),
        DATA=str(data),
    )
    env.pop("RAY_ADDRESS", None)
    try:
        proc = subprocess.run(
            ["unshare", "--net", "--pid", "--fork", "--mount-proc", "bash", "-c", CLUSTER_SCRIPT],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        shutil.rmtree(ray_tmp, ignore_errors=True)
    log = f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    assert proc.returncode == 0, log
    assert "Connected to Ray cluster" in proc.stderr, log
    assert "Started a local Ray instance" not in proc.stderr, log
    assert "1 to run" in proc.stdout, log
    # a pattern that names no cell of the datasets present (no Can dataset here) is reported
    assert "--only can-lowdim/bcq names no cell of the datasets in" in proc.stdout, log
    assert "(lift-scripted)" in proc.stdout, log
    result = json.loads((out / "cells" / "lift-scripted-lowdim" / "bc" / "seed1.json").read_text())
    assert result["budget"] == "smoke" and [e["epoch"] for e in result["curve"]] == [1, 2]
    assert "Lift (low-dim)" in (out / "table2.md").read_text()


def _session_processes(sid: int) -> list[str]:
    """The command lines of the live processes in session ``sid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
            fields = text[text.rindex(")") + 2 :].split()
            if int(fields[3]) == sid and fields[0] != "Z":
                found.append((stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode())
        except (OSError, ValueError):
            continue  # gone meanwhile
    return found


@needs_binary
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_or_kill_stops_the_sweep_and_its_cells(tmp_path, signum):
    """SIGINT (Ctrl-C) or SIGTERM (``kill``) to the sweep's driver while a cell trains ends it
    within seconds: exit 130 with the cells it stopped named, no process of its (local) Ray
    left, no result written for the stopped cell, and its resume state kept for the next run."""
    # the quick budget's batches of 100 need more than the fixture's one validation demo
    data = tmp_path / "datasets"
    _cli("datasets", "--out", str(data), "--only", "lift-scripted", "--demos", "20", "--no-images")
    out = tmp_path / "interrupted"
    env = dict(os.environ, DS4D_BIN=DS4D_BIN, PYTHONUNBUFFERED="1")
    args = ["table2", "--out", str(out), "--datasets", str(data), "--budget", "quick"]
    args += ["--seeds", "1", "--num-cpus", "1", "--only", "lift-scripted-lowdim/bc_rnn"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "ds4d.experiments", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # as a foreground command: a run started in the background (CI's, for one) hands its
        # children SIGINT ignored, and a driver started so ignores Ctrl-C too
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    resume = out / "runs" / "lift-scripted-lowdim_bc_rnn_seed1" / "resume.json"
    deadline = time.monotonic() + 240
    while not resume.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    if not resume.exists():
        proc.kill()
        stdout, stderr = proc.communicate()
        failed = "\n".join(p.read_text() for p in out.glob("failed/**/*.txt"))
        raise AssertionError(f"the cell reached no epoch\n{stdout}\n{stderr}\n{failed}")
    os.kill(proc.pid, signum)
    sent = time.monotonic()
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError(f"the sweep went on for 60 s after {signum!r}") from None
    took = time.monotonic() - sent
    assert proc.returncode == 130, f"{proc.returncode}\n{stdout}\n{stderr}"
    assert "interrupted: 1 unfinished cell(s) stopped (lift-scripted-lowdim/bc_rnn/seed1)" in stdout
    assert "interrupted" in stderr
    assert took < 30, f"{took:.1f} s from {signum!r} to exit"
    left = _session_processes(proc.pid)
    for _ in range(50):
        if not left:
            break
        time.sleep(0.2)
        left = _session_processes(proc.pid)
    assert not left, f"left running after the sweep: {left}"
    assert not (out / "cells").exists() or not list((out / "cells").rglob("*.json"))
    state = json.loads(resume.read_text())
    assert 1 <= state["epoch"] < 50, state


@needs_binary
def test_gmm_probe_reads_a_mixture_head_at_the_grasp(sweep, tmp_path):
    """``gmm`` on BC and BC-RNN checkpoints with robomimic's GMM heads (the operators' `mh`
    settings, trained for the smoke budget on the fixture's Lift demos): every state read, hover
    states where the data opens and holding states where it closes, weights that are
    probabilities; a checkpoint without a GMM head or a dataset without the keys is refused with
    exit 2 naming why."""
    import h5py
    import numpy as np
    import robomimic.utils.torch_utils as TorchUtils

    from ds4d.robomimic.loop import train

    data, out, _ = sweep
    dataset = data / "lift-scripted.hdf5"
    checkpoints = {}
    for algo in ("bc", "bc_rnn"):
        cell = Cell("lift-scripted", "lift", "operators", "lowdim", algo, 1)
        config = cell_config(cell, str(dataset), str(tmp_path / "runs"), BUDGETS["smoke"])
        assert config.algo.gmm.enabled
        run = train(config, TorchUtils.get_torch_device(try_to_use_cuda=False))
        checkpoints[algo] = next((Path(run["run_dir"]) / "models").glob("model_epoch_2*.pth"))

    with h5py.File(dataset, "r") as f:
        total = sum(len(f[f"data/{d}/actions"]) for d in f["data"])
    for algo, checkpoint in checkpoints.items():
        proc = _run("gmm", str(checkpoint), "--dataset", str(dataset), "--json")
        assert proc.returncode == 0, proc.stderr
        result = json.loads(proc.stdout)
        assert result["algo"] == "bc" and result["epoch"] == 2 and result["states"] == total
        assert result["rnn_horizon"] == (10 if algo == "bc_rnn" else None)
        hover, holding = result["hover"], result["holding"]
        assert hover["states"] > 20 and holding["states"] > 20, result
        assert hover["data_closing_fraction"] == 0.0 and holding["data_closing_fraction"] == 1.0
        for s in (hover, holding):
            assert 0.0 <= s["closing_weight_mean"] <= 1.0
            assert len(s["modes"]) == 5
            assert abs(sum(m["weight"] for m in s["modes"]) - 1.0) < 1e-4
            assert all(m["gripper_scale"] > 0 for m in s["modes"])
        text = _run("gmm", str(checkpoint), "--dataset", str(dataset))
        assert text.returncode == 0 and "closing modes' weight mean" in text.stdout
    # the smoke sweep's scripted BC has no GMM head (robomimic's `ph` settings)
    plain = next((out / "runs").glob("lift-scripted-lowdim_bc_seed1*/*/models/model_epoch_2*.pth"))
    proc = _run("gmm", str(plain), "--dataset", str(dataset))
    assert proc.returncode == 2 and "has no GMM head" in proc.stderr, proc.stderr
    bare = tmp_path / "bare.hdf5"
    with h5py.File(bare, "w") as f:
        f.create_dataset("data/demo_0/obs/robot0_eef_pos", data=np.zeros((3, 3)))
        f.create_dataset("data/demo_0/actions", data=np.zeros((3, 7)))
    proc = _run("gmm", str(checkpoints["bc"]), "--dataset", str(bare))
    assert proc.returncode == 2 and "observations lack" in proc.stderr, proc.stderr
    proc = _run("gmm", str(tmp_path / "none.pth"), "--dataset", str(dataset))
    assert proc.returncode == 2 and "no such checkpoint" in proc.stderr


@needs_binary
def test_trim_ends_every_demo_at_its_first_success(sweep, tmp_path):
    """``trim``: every per-step array of each demo (images too) cut at its first success step
    (``--keep-steps K``: K steps into it), ``dones`` and the sample counts following, the masks
    and the source file unchanged, a manifest that says so and that the sweep and robomimic's
    own loader read; an untrimmable folder (no success in a demo, trimmed already, the same
    folder) exits 2 naming why."""
    import h5py
    import numpy as np
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.utils.dataset import SequenceDataset

    from ds4d.experiments.datasets import load_manifests

    data, _, _ = sweep
    source = data / "lift-scripted.hdf5"
    before = source.stat().st_mtime_ns
    out = tmp_path / "first-success"
    proc = _cli("trim", "--datasets", str(data), "--out", str(out), "--only", "lift-scripted")
    assert "lift-scripted: 10 demos" in proc.stdout, proc.stdout
    trimmed = out / "lift-scripted.hdf5"
    with h5py.File(source, "r") as fs, h5py.File(trimmed, "r") as ft:
        total = 0
        for name in fs["data"]:
            s, t = fs["data"][name], ft["data"][name]
            rewards = s["rewards"][:]
            first = int(np.nonzero(rewards >= 1.0)[0][0])
            # ds4d records until the success held 10 steps: 9 steps after the first go
            assert len(rewards) == first + 10, (name, len(rewards), first)
            end = first + 1
            assert t.attrs["num_samples"] == end and len(t["actions"]) == end
            for key in ("actions", "actions_abs", "rewards", "states"):
                assert np.array_equal(t[key][:], s[key][:end]), key
            for group in ("obs", "next_obs"):
                assert set(t[group]) == set(s[group])
                for key in t[group]:
                    assert np.array_equal(t[group][key][:], s[group][key][:end]), key
            assert t["obs/agentview_image"].shape == (end, 84, 84, 3)
            assert t["rewards"][-1] == 1.0 and (t["rewards"][:-1] < 1.0).all()
            assert t["dones"][:].tolist() == [0] * (end - 1) + [1]
            total += end
        assert ft["data"].attrs["total"] == total
        for mask in fs["mask"]:
            assert ft[f"mask/{mask}"][:].tolist() == fs[f"mask/{mask}"][:].tolist()
    assert source.stat().st_mtime_ns == before
    (manifest,) = load_manifests(out)
    assert manifest["spec"]["trim"] == "first-success" and manifest["samples"] == total
    assert manifest["source"].endswith("every demo ends at its first success step")
    index = json.loads((out / "datasets.json").read_text())
    assert index["datasets"]["lift-scripted"]["samples"] == total
    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": ["object"], "rgb": []}})
    loaded = SequenceDataset(
        str(trimmed), ["object"], ("actions", "rewards", "dones"), seq_length=10
    )
    assert len(loaded) == total
    assert loaded[len(loaded) - 1]["actions"].shape == (10, 7)

    three = tmp_path / "three"
    _cli("trim", "--datasets", str(data), "--out", str(three), "--keep-steps", "3")
    with h5py.File(three / "lift-scripted.hdf5", "r") as f:
        assert all(int((f["data"][n]["rewards"][:] >= 1.0).sum()) == 3 for n in f["data"])
    assert (
        json.loads((three / "lift-scripted.json").read_text())["spec"]["trim"] == "first-success+2"
    )

    def refused(*args: str) -> str:
        proc = _run("trim", *args, timeout=120)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        return proc.stderr

    assert "trimmed already" in refused("--datasets", str(out), "--out", str(tmp_path / "again"))
    assert "another folder" in refused("--datasets", str(data), "--out", str(data))
    broken = tmp_path / "broken"
    broken.mkdir()
    shutil.copy(source, broken / "lift-scripted.hdf5")
    shutil.copy(data / "lift-scripted.json", broken / "lift-scripted.json")
    with h5py.File(broken / "lift-scripted.hdf5", "r+") as f:
        f["data/demo_3/rewards"][:] = 0.0
    err = refused("--datasets", str(broken), "--out", str(tmp_path / "b2"))
    assert "demo_3 has no success step" in err, err
    assert not (tmp_path / "b2" / "lift-scripted.hdf5").exists()
