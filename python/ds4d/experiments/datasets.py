"""The datasets of the Table 2 experiment, regenerated from seeds with the ``ds4d`` binary.

For Lift, Pick-and-Place Can and Nut Assembly Square there are two sources:

- ``scripted``: the task's scripted expert (``ds4d record --policy scripted --images``), low-dim
  observations plus 84x84 ``agentview`` and ``robot0_eye_in_hand`` images;
- ``operators``: ``ds4d study simulate`` with SIMULATED MTM operators (model stand-ins, never
  human data), one study of several operators, then ``ds4d dataset render`` for the images.

Each dataset is one robomimic HDF5 file ``DIR/<name>.hdf5`` with ds4d's masks (``train`` /
``valid``, ``20_percent``, ``50_percent`` and their ``_train`` / ``_valid`` halves) and a
manifest ``DIR/<name>.json`` written (atomically) once the file is complete and checked; a
dataset whose manifest matches its spec is not generated again.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

#: The masks every dataset must carry (robomimic's names).
REQUIRED_MASKS = (
    "train",
    "valid",
    "20_percent",
    "20_percent_train",
    "20_percent_valid",
    "50_percent",
    "50_percent_train",
    "50_percent_valid",
)
#: The cameras of robomimic's image datasets, at robomimic's size.
CAMERAS = ("agentview", "robot0_eye_in_hand")
IMAGE_SIZE = 84
#: Manifest format version (bump when the generation changes).
MANIFEST_VERSION = 1
#: Revision of each task's scripted expert (``ds4d::policy::scripted``) that its scripted
#: dataset is made with, part of the spec: a dataset made by an older expert is made again.
#: pick_place_can 2: lets go at a reachable point of the compartment (before: ~410-step demos
#: with a 300-step wait at the edge of the arm's reach). nut_assembly_square 2: grips the
#: handle's part outside the ring (before: its centre, where the fingers could land on the ring
#: and stall; 200 of 216 attempts succeeded, now 215 of 216). pick_place_can 3: lets go as the
#: gripper passes down through 0.955 m, still moving, instead of at the end of a slowing
#: approach to 0.93 m, whose last "close" steps and first "open" step were the same state.
SCRIPTED_EXPERT_REVISION = {"lift": 1, "pick_place_can": 3, "nut_assembly_square": 2}
#: Revision of the simulated operators' plan for each task (``ds4d::study::operators``), part
#: of an operators dataset's spec the same way. pick_place_can 1: the first plan for the can
#: (carried at 1.10 m, aligned within 8 mm before the descent). nut_assembly_square 1: the first
#: plan for the square nut (the handle gripped in two reaches, the nut turned square to its peg,
#: carried over it, lowered to just above its top, then down it and let go).
OPERATOR_PLAN_REVISION = {"lift": 0, "pick_place_can": 1, "nut_assembly_square": 1}


@dataclass(frozen=True)
class Operator:
    """A simulated operator of the study file (``[operators.simulated]``)."""

    id: str
    reaction_time_s: float
    fitts_b_s_per_bit: float
    fitts_b_practised_s_per_bit: float
    tremor_rms_m: float
    endpoint_noise_fraction: float
    hand_workspace_radius_m: float


#: Simulated operators with different speed, precision, tremor and reach (the seed paper's
#: six people are the model, not the data: these are stand-ins).
OPERATORS = (
    Operator("S1", 0.25, 0.22, 0.12, 0.00015, 0.06, 0.15),
    Operator("S2", 0.30, 0.30, 0.15, 0.00020, 0.09, 0.10),
    Operator("S3", 0.20, 0.18, 0.10, 0.00010, 0.05, 0.18),
    Operator("S4", 0.35, 0.35, 0.18, 0.00030, 0.10, 0.12),
    Operator("S5", 0.22, 0.25, 0.11, 0.00012, 0.07, 0.14),
    Operator("S6", 0.28, 0.28, 0.14, 0.00025, 0.08, 0.11),
    Operator("S7", 0.24, 0.20, 0.12, 0.00018, 0.06, 0.16),
    Operator("S8", 0.32, 0.32, 0.16, 0.00022, 0.09, 0.13),
)
MIN_OPERATORS = 6


def operators_for(demos: int) -> tuple[str, ...]:
    """The fewest operators (at least six, the seed paper's count) that share ``demos`` trials
    evenly (Lift 238 = 7 x 34, Can 70 = 7 x 10, Square 200 = 8 x 25); six when none does."""
    for n in range(MIN_OPERATORS, len(OPERATORS) + 1):
        if demos % n == 0:
            return tuple(o.id for o in OPERATORS[:n])
    return tuple(o.id for o in OPERATORS[:MIN_OPERATORS])


@dataclass(frozen=True)
class DatasetSpec:
    """One dataset: a task, a source and how many demonstrations, from a seed."""

    name: str
    task: str
    source: str  # "scripted" | "operators"
    demos: int
    seed: int
    images: bool = True
    operators: tuple[str, ...] = field(default=())
    #: the scripted expert's revision (``SCRIPTED_EXPERT_REVISION``), or the simulated
    #: operators' plan's (``OPERATOR_PLAN_REVISION``)
    expert_revision: int = 0
    #: scripted: the std of the Gaussian noise on the expert's executed arm actions
    #: (``ds4d record --action-noise``), 0 for none
    action_noise: float = 0.0
    #: what the recorded actions' gripper value means (``ds4d record --gripper-action``, a
    #: study's ``[study] gripper_action``): ``"robosuite"`` (robosuite's sign rule, the
    #: experiment's default: the expert's openings and the operators' pinch as its grasp toggle,
    #: +1 / -1; one stray step of a learned policy's gripper output moves the fingers a quarter
    #: of the range instead of dropping the object) or ``"target"`` (ds4d's opening target)
    gripper_action: str = "target"
    #: operators: when the master's target becomes the robot's goal (the study's ``[study]
    #: master_goal``): ``"per-control-step"`` (robosuite's: one delta action a control step,
    #: held, so the demonstrations replay from their actions) or ``"every-substep"`` (the live
    #: session's lowest-latency path, whose recorded actions replay with a millimetre or so of
    #: drift a step); empty for scripted datasets
    master_goal: str = ""

    @property
    def file_name(self) -> str:
        return f"{self.name}.hdf5"

    def describe_source(self) -> str:
        """The source as tables and figures name it."""
        if self.source == "scripted":
            notes = []
            if self.action_noise > 0:
                notes.append(f"action noise {self.action_noise:g}")
            if self.gripper_action == "robosuite":
                notes.append("robosuite's gripper rule")
            return "scripted expert" + (f" ({', '.join(notes)})" if notes else "")
        rule = ", robosuite's gripper rule" if self.gripper_action == "robosuite" else ""
        if self.master_goal == "per-control-step":
            rule += ", one action a control step"
        return (
            f"SIMULATED MTM operators (n={len(self.operators)}; model stand-ins, not people{rule})"
        )


#: Paper counts: 200 scripted demos per task; the seed paper's human counts for the operators
#: (Lift 238, Can 70) and robomimic's proficient-human Square count (200).
TASKS = ("lift", "pick_place_can", "nut_assembly_square")
SHORT = {"lift": "lift", "pick_place_can": "can", "nut_assembly_square": "square"}
OPERATOR_DEMOS = {"lift": 238, "pick_place_can": 70, "nut_assembly_square": 200}
SCRIPTED_DEMOS = 200
SMALL_SCRIPTED_DEMOS = 20
SMALL_OPERATOR_TRIALS = 3  # per operator
#: ``ds4d record --gripper-action``'s rules
GRIPPER_ACTIONS = ("robosuite", "target")
#: The operators' datasets take the master's target once a control step, as robosuite's
#: teleoperation does: their recorded actions are the executed ones (with the target at every
#: substep, none of the 238 Lift demos replayed from its actions bit for bit; ds4d-0.5.0)
OPERATOR_MASTER_GOAL = "per-control-step"


def all_specs(
    small: bool = False,
    demos: int | None = None,
    images: bool = True,
    action_noise: float = 0.0,
    gripper_action: str = "robosuite",
) -> list[DatasetSpec]:
    """Every dataset of the experiment (``small``: 20 scripted demos and 3 trials per simulated
    operator, for trying the pipeline; ``demos`` overrides every count; ``action_noise``: the
    noise on the scripted expert's executed arm actions, ``ds4d record --action-noise``;
    ``gripper_action``: every dataset's gripper rule, ``ds4d record --gripper-action`` and the
    studies' ``[study] gripper_action``)."""
    if gripper_action not in GRIPPER_ACTIONS:
        raise ValueError(f"gripper_action {gripper_action!r} is not one of {GRIPPER_ACTIONS}")
    specs = []
    for k, task in enumerate(TASKS):
        short = SHORT[task]
        scripted = demos or (SMALL_SCRIPTED_DEMOS if small else SCRIPTED_DEMOS)
        specs.append(
            DatasetSpec(
                f"{short}-scripted",
                task,
                "scripted",
                scripted,
                100_000 * (k + 1),
                images,
                expert_revision=SCRIPTED_EXPERT_REVISION[task],
                action_noise=action_noise,
                gripper_action=gripper_action,
            )
        )
        operated = demos or (
            SMALL_OPERATOR_TRIALS * len(OPERATORS) if small else OPERATOR_DEMOS[task]
        )
        specs.append(
            DatasetSpec(
                f"{short}-operators",
                task,
                "operators",
                operated,
                2026 + k,
                images,
                operators_for(operated),
                expert_revision=OPERATOR_PLAN_REVISION[task],
                gripper_action=gripper_action,
                master_goal=OPERATOR_MASTER_GOAL,
            )
        )
    return specs


def find_ds4d(explicit: str | None = None) -> str:
    """The ds4d binary: ``explicit``, ``$DS4D_BIN``, the release build of the repository this
    source is in or of the current directory, or PATH."""
    candidates = [explicit, os.environ.get("DS4D_BIN")]
    for root in (Path(__file__).resolve().parents[3], Path.cwd()):
        candidates.append(str(root / "target" / "release" / "ds4d"))
    candidates.append(shutil.which("ds4d"))
    for candidate in candidates:
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise FileNotFoundError(
        "no ds4d binary: pass --ds4d, set DS4D_BIN, build target/release/ds4d "
        "(cargo build --release) or put ds4d on PATH"
    )


class DatasetUnavailable(RuntimeError):
    """ds4d cannot make this dataset (e.g. the simulated operators have no plan for the task)."""


def _run(cmd: list[str], log: Path) -> subprocess.CompletedProcess:
    """Runs ds4d, its output appended to ``log``; raises with the output's tail on failure."""
    with open(log, "a") as f:
        f.write(f"$ {' '.join(cmd)}\n")
        f.flush()
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        f.write(proc.stdout)
    if proc.returncode != 0:
        tail = "\n".join(proc.stdout.strip().splitlines()[-15:])
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{tail}")
    return proc


def count_demos(path: Path) -> int:
    """Demonstrations under ``/data``."""
    import h5py

    with h5py.File(path, "r") as f:
        return len(f["data"].keys()) if "data" in f else 0


def check_dataset(path: Path, images: bool) -> dict[str, Any]:
    """Checks a dataset as robomimic will read it: demos under ``/data``, every required mask
    (non-empty, naming existing demos; train and valid disjoint and covering all demos), the
    images when asked for, ``env_args``. Returns a summary; raises ``ValueError`` otherwise."""
    import h5py

    with h5py.File(path, "r") as f:
        if "data" not in f or len(f["data"]) == 0:
            raise ValueError(f"{path}: no demonstrations under /data")
        data = f["data"]
        names = set(data.keys())
        env_args = json.loads(data.attrs["env_args"])
        if not str(env_args.get("env_version", "")).startswith("ds4d-"):
            raise ValueError(f"{path}: env_args has no ds4d env_version: {env_args}")
        masks = {}
        for key in REQUIRED_MASKS:
            if f"mask/{key}" not in f:
                raise ValueError(f"{path}: mask/{key} is missing")
            masks[key] = {m.decode() if isinstance(m, bytes) else str(m) for m in f[f"mask/{key}"]}
            if not masks[key] <= names:
                raise ValueError(f"{path}: mask/{key} names demos that are not in /data")
            if not masks[key] and key not in ("20_percent_valid", "50_percent_valid", "valid"):
                raise ValueError(f"{path}: mask/{key} is empty")
        if masks["train"] & masks["valid"] or masks["train"] | masks["valid"] != names:
            raise ValueError(f"{path}: mask/train and mask/valid do not split /data")
        first = data[sorted(names, key=lambda n: int(n.split("_")[-1]))[0]]
        obs_keys = sorted(first["obs"].keys())
        if images:
            for camera in CAMERAS:
                key = f"{camera}_image"
                if key not in first["obs"]:
                    raise ValueError(f"{path}: {first.name}/obs has no {key}")
                shape = first["obs"][key].shape[1:]
                if shape != (IMAGE_SIZE, IMAGE_SIZE, 3):
                    raise ValueError(f"{path}: {key} is {shape}, expected 84x84x3")
        samples = int(sum(data[n].attrs.get("num_samples", len(data[n]["actions"])) for n in names))
        operators = sorted(
            {str(data[n].attrs["operator"]) for n in names if "operator" in data[n].attrs}
        )
        return {
            "demos": len(names),
            "samples": samples,
            "masks": {k: len(v) for k, v in masks.items()},
            "obs_keys": obs_keys,
            "env_name": env_args.get("env_name"),
            "env_version": env_args.get("env_version"),
            "gripper_action": env_args.get("env_kwargs", {}).get("gripper_action", "target"),
            "operators": operators,
        }


def _write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as f:
        json.dump(payload, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def current_env_version() -> str:
    """The installed ds4d's ``env_version`` (the simulator every rollout runs in)."""
    import ds4d

    return ds4d.env_version()


def load_manifest(directory: Path, spec: DatasetSpec) -> dict[str, Any] | None:
    """The manifest of a complete dataset that matches ``spec`` and was recorded by this ds4d
    (its ``env_version``: another version's observations or physics may differ); None
    otherwise."""
    path = directory / f"{spec.name}.json"
    if not path.exists() or not (directory / spec.file_name).exists():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if manifest.get("version") != MANIFEST_VERSION or manifest.get("spec") != _spec_dict(spec):
        return None
    if manifest.get("env_version") != current_env_version():
        return None
    return manifest


def load_manifests(directory: Path) -> list[dict[str, Any]]:
    """Every complete dataset's manifest in ``directory`` (sorted by name), with its path."""
    out = []
    for path in sorted(Path(directory).glob("*.json")):
        try:
            manifest = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(manifest, dict) or manifest.get("version") != MANIFEST_VERSION:
            continue
        hdf5 = Path(directory) / f"{manifest['spec']['name']}.hdf5"
        if hdf5.exists():
            manifest["path"] = str(hdf5.resolve())
            out.append(manifest)
    return out


def _spec_dict(spec: DatasetSpec) -> dict[str, Any]:
    d = asdict(spec)
    d["operators"] = list(spec.operators)
    if not spec.master_goal:
        # scripted datasets have no master (and their specs stay as they were made)
        del d["master_goal"]
    return d


def _record_scripted(ds4d_bin: str, spec: DatasetSpec, out: Path, log: Path) -> int:
    """Scripted demos until ``spec.demos`` succeeded: ``ds4d record`` from ``spec.seed``, and
    for every attempt that failed (kept under ``/rejected``) more attempts at the next seeds,
    appended. Returns the attempts made (deterministic for a seed)."""
    attempts = 0
    for _ in range(20):
        have = count_demos(out) if out.exists() else 0
        if have >= spec.demos:
            return attempts
        n = spec.demos - have
        cmd = [ds4d_bin, "record", "--task", spec.task, "--policy", "scripted"]
        cmd += ["--episodes", str(n), "--seed", str(spec.seed + attempts), "--out", str(out)]
        cmd += ["--operator", "scripted", "--gripper-action", spec.gripper_action]
        if spec.action_noise > 0:
            cmd += ["--action-noise", repr(spec.action_noise)]
        if spec.images:
            cmd += ["--images", "--cameras", ",".join(CAMERAS)]
            cmd += ["--size", f"{IMAGE_SIZE}x{IMAGE_SIZE}"]
        _run(cmd, log)
        attempts += n
    raise RuntimeError(f"{spec.name}: the scripted expert failed too often ({attempts} attempts)")


def study_toml(spec: DatasetSpec) -> str:
    """The study file of a simulated-operator dataset: its operators on one MTM interface and
    the task, enough trials per operator for ``spec.demos`` demonstrations."""
    operators = [o for o in OPERATORS if o.id in spec.operators]
    trials = -(-spec.demos // len(operators))
    lines = [
        "# generated by python -m ds4d.experiments datasets: SIMULATED operators",
        "[study]",
        f'name = "{spec.name}"',
        f"seed = {spec.seed}",
        f"trials_per_cell = {trials}",
        'order = "fixed"',
        "give_up_after_secs = 60.0",
        f"first_layout_seed = {spec.seed * 1000}",
        f'gripper_action = "{spec.gripper_action}"',
        f'master_goal = "{spec.master_goal or "every-substep"}"',
        "",
        "[rest]",
        "every_trials = 0",
        "between_interfaces = false",
        "duration_secs = 0.0",
        "",
    ]
    for o in operators:
        lines += [
            "[[operators]]",
            f'id = "{o.id}"',
            "[operators.simulated]",
            f"reaction_time_s = {o.reaction_time_s}",
            f"fitts_b_s_per_bit = {o.fitts_b_s_per_bit}",
            f"fitts_b_practised_s_per_bit = {o.fitts_b_practised_s_per_bit}",
            f"tremor_rms_m = {o.tremor_rms_m}",
            f"endpoint_noise_fraction = {o.endpoint_noise_fraction}",
            f"hand_workspace_radius_m = {o.hand_workspace_radius_m}",
            "",
        ]
    lines += [
        "[[interfaces]]",
        'id = "mtm"',
        'kind = "mtm"',
        "scale = 1.0",
        "master_rate_hz = 200.0",
        "",
        "[[tasks]]",
        f'name = "{spec.task}"',
        "",
    ]
    return "\n".join(lines)


def _simulate_operators(ds4d_bin: str, spec: DatasetSpec, directory: Path, log: Path) -> Path:
    """Runs the study with simulated operators; returns its dataset (moved to the spec's file)."""
    study_dir = directory / f"{spec.name}.study"
    if study_dir.exists():
        shutil.rmtree(study_dir)
    study_dir.mkdir(parents=True)
    config = study_dir / "study.toml"
    config.write_text(study_toml(spec))
    try:
        _run([ds4d_bin, "study", "simulate", "--config", str(config), "--out", str(study_dir)], log)
    except RuntimeError as error:
        if "no plan" in str(error):
            raise DatasetUnavailable(str(error).splitlines()[-1]) from error
        raise
    produced = study_dir / f"demos_{spec.task}.hdf5"
    if not produced.exists():
        raise RuntimeError(f"{spec.name}: study simulate wrote no {produced.name}")
    return produced


def generate(
    spec: DatasetSpec, directory: Path, ds4d_bin: str, force: bool = False
) -> dict[str, Any]:
    """Makes one dataset unless a complete one is there; returns its manifest."""
    directory.mkdir(parents=True, exist_ok=True)
    if not force:
        manifest = load_manifest(directory, spec)
        if manifest is not None:
            manifest["path"] = str(directory / spec.file_name)
            manifest["reused"] = True
            return manifest
    out = directory / spec.file_name
    log = directory / f"{spec.name}.log"
    for stale in (out, directory / f"{spec.name}.json", log):
        stale.unlink(missing_ok=True)
    extra: dict[str, Any] = {}
    if spec.source == "scripted":
        extra["attempts"] = _record_scripted(ds4d_bin, spec, out, log)
    else:
        produced = _simulate_operators(ds4d_bin, spec, directory, log)
        shutil.copyfile(produced, out)
        extra["study"] = str(directory / f"{spec.name}.study")
        extra["trials_csv"] = str(directory / f"{spec.name}.study" / "trials.csv")
        if spec.images:
            cmd = [ds4d_bin, "dataset", "render", str(out), "--cameras", ",".join(CAMERAS)]
            _run(cmd + ["--size", f"{IMAGE_SIZE}x{IMAGE_SIZE}"], log)
    summary = check_dataset(out, spec.images)
    if summary["gripper_action"] != spec.gripper_action:
        raise RuntimeError(
            f"{out}: recorded with the gripper rule {summary['gripper_action']!r}, "
            f"its spec asks for {spec.gripper_action!r}"
        )
    if spec.source == "operators" and summary["demos"] < spec.demos:
        extra["short_by"] = spec.demos - summary["demos"]
    manifest = {
        "version": MANIFEST_VERSION,
        "spec": _spec_dict(spec),
        "source": spec.describe_source(),
        **summary,
        **extra,
    }
    _write_json_atomic(directory / f"{spec.name}.json", manifest)
    manifest["path"] = str(out)
    manifest["reused"] = False
    return manifest


def write_index(
    directory: Path,
    manifests: list[dict[str, Any]],
    unavailable: dict[str, str],
    made: list[str],
) -> dict[str, Any]:
    """Writes ``DIR/datasets.json``: every complete dataset of the folder and the reasons the
    unavailable ones could not be made. ``made`` names the datasets this run was asked for; the
    index's other entries (from an earlier run with another ``--only``) stay while their file and
    manifest are still there, so a run for one dataset does not drop the others from the index."""
    index_path = directory / "datasets.json"
    try:
        before = json.loads(index_path.read_text())
    except (OSError, ValueError):
        before = {}
    datasets: dict[str, Any] = {}
    for name, entry in (before.get("datasets") or {}).items():
        if name in made or not isinstance(entry, dict):
            continue
        if Path(str(entry.get("path", ""))).is_file() and (directory / f"{name}.json").is_file():
            datasets[name] = entry
    for m in manifests:
        datasets[m["spec"]["name"]] = {k: m[k] for k in ("path", "demos", "samples")}
    kept_unavailable = {
        name: reason
        for name, reason in (before.get("unavailable") or {}).items()
        if name not in made and name not in datasets
    }
    index = {
        "datasets": dict(sorted(datasets.items())),
        "unavailable": dict(sorted({**kept_unavailable, **unavailable}.items())),
    }
    _write_json_atomic(index_path, index)
    return index


def generate_all(
    directory: Path,
    ds4d_bin: str,
    specs: list[DatasetSpec],
    force: bool = False,
    echo=print,
) -> tuple[list[dict[str, Any]], dict[str, str]]:
    """Makes every dataset of ``specs`` that is not complete yet. Returns the manifests and, by
    name, the datasets ds4d cannot make (with the reason)."""
    manifests, unavailable = [], {}
    for spec in specs:
        echo(f"dataset {spec.name}: {spec.demos} demos of {spec.task}, {spec.describe_source()}")
        try:
            manifest = generate(spec, directory, ds4d_bin, force=force)
        except DatasetUnavailable as error:
            unavailable[spec.name] = str(error)
            echo(f"  UNAVAILABLE: {error}")
            continue
        manifests.append(manifest)
        state = "complete, reused" if manifest.get("reused") else "written"
        short = f", {manifest['short_by']} short (give-ups)" if manifest.get("short_by") else ""
        echo(
            f"  {state}: {manifest['demos']} demos, {manifest['samples']} samples, masks "
            f"{manifest['masks']}{short} -> {manifest['path']}"
        )
        sys.stdout.flush()
    return manifests, unavailable
