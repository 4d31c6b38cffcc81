"""The cells of the Table 2 sweep (dataset x observations x algorithm x seed, plus the 20% / 50%
subsets), the budgets, and each cell's robomimic config.

A cell's config is robomimic 0.3.0's own: ``config_factory`` for the algorithm, then the
functions of robomimic's ``scripts/generate_paper_configs.py`` that set the paper's settings
(``modify_config_for_default_low_dim_exp`` / ``modify_config_for_default_image_exp``, and
``modify_bc_config_for_dataset``, ``modify_bc_rnn_config_for_dataset`` or
``modify_bcq_config_for_dataset``). Its ``modify_config_for_dataset`` needs robomimic's dataset
registry, so the few settings it makes are made here the same way: the rollout horizon (400),
validation on, and the filter keys ``train`` / ``valid`` (``20_percent_train`` /
``20_percent_valid`` for a subset). Each source takes the robomimic dataset type it is
(``DATASET_TYPES``): the simulated operators' demonstrations stand in for several people
(``mh``: GMM heads; BCQ's larger networks and learned GMM prior); the scripted expert's are a
proficient demonstrator's (``ph``: learning rate 1e-4), with the GMM heads off
(``NO_GMM_SOURCES``), as robomimic's paper configs do for its machine-generated data ("machine-
generated datasets don't use GMM"): a GMM fits the expert's noise-free actions with collapsed
variances. Measured on scripted Lift (low-dim BC, 50 rollouts every 50 epochs): a GMM head 10%
after 25 epochs against 90% without (ds4d 0.2.0, 20 rollouts); ``mg``'s learning rate 1e-3
98 / 68 / 96 / 46 % at epochs 50 / 100 / 150 / 200 against 100 / 94 / 96 / 100 % at 1e-4
(ds4d 0.3.0, seed 1).

The budget then changes only how long a cell trains and how often it is evaluated:
``paper`` changes nothing (2000 epochs of 100 steps for low-dim, 600 of 500 for images, 50
rollouts every 50 / 20 epochs); ``quick`` fits a 2-core CPU machine; ``long`` one background
session of it; ``extended`` (600 low-dim epochs) several, its cells resuming where a session
stopped them; ``smoke`` checks the pipeline in seconds (tests).
"""

from __future__ import annotations

import fnmatch
from dataclasses import asdict, dataclass
from typing import Any

#: robomimic's algorithms of Table 2 (BC-RNN is robomimic's ``bc`` with an RNN).
ALGOS = ("bc", "bc_rnn", "bcq")
ALGO_LABELS = {"bc": "BC", "bc_rnn": "BC-RNN", "bcq": "BCQ"}
OBS = ("lowdim", "image")
OBS_LABELS = {"lowdim": "low-dim", "image": "image"}
TASK_LABELS = {
    "lift": "Lift",
    "pick_place_can": "Pick-and-Place Can",
    "nut_assembly_square": "Assembly (Square)",
}
TASK_ORDER = {"lift": 0, "pick_place_can": 1, "nut_assembly_square": 2}
#: robomimic's task names (only for the paper modifiers' asserts, which accept any name).
ROBOMIMIC_TASK = {"lift": "lift", "pick_place_can": "can", "nut_assembly_square": "square"}
#: The dataset-size subsets (robomimic's filter keys) and the tasks and algorithm that run them
#: (robomimic's dataset-size study: BC-RNN; the seed paper: Lift and Pick-and-Place).
SUBSETS = ("20_percent", "50_percent")
SUBSET_TASKS = ("lift", "pick_place_can")
SUBSET_ALGOS = ("bc_rnn",)
#: robomimic's dataset type of each source (generate_paper_configs' ``dataset_type``).
DATASET_TYPES = {"scripted": "ph", "operators": "mh"}
#: Sources whose BC and BC-RNN heads are deterministic (no GMM): noise-free actions.
NO_GMM_SOURCES = frozenset({"scripted"})
#: The evaluation the issue fixes: 50 episodes of horizon 400 (robomimic's Lift/Can/Square).
ROLLOUT_N = 50
ROLLOUT_HORIZON = 400


@dataclass(frozen=True)
class Budget:
    """How long cells train: robomimic settings applied over the paper's, per observation kind
    and algorithm (``overrides[obs][algo]``; ``"*"`` for every algorithm)."""

    name: str
    description: str
    overrides: dict[str, dict[str, dict[str, Any]]]

    def for_cell(self, obs: str, algo: str) -> dict[str, Any]:
        """The nested robomimic overrides of one cell (empty: the paper's settings)."""
        by_algo = self.overrides.get(obs, {})
        merged: dict[str, Any] = {}
        for key in ("*", algo):
            _merge(merged, by_algo.get(key, {}))
        return merged

    def label(self) -> str:
        """What every output says about the budget."""
        if self.name == "paper":
            return "budget: paper (robomimic's epochs)"
        return f"budget: {self.name.upper()} ({self.description}), NOT the paper's epochs"


def _merge(into: dict[str, Any], other: dict[str, Any]) -> dict[str, Any]:
    for key, value in other.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value
    return into


def _schedule(epochs: int, rate: int, steps: int | None = None) -> dict[str, Any]:
    """Epochs, rollout rate and checkpoints every ``rate`` epochs (last one included)."""
    experiment: dict[str, Any] = {
        "rollout": {"rate": rate},
        "save": {"every_n_epochs": rate},
    }
    if steps is not None:
        experiment["epoch_every_n_steps"] = steps
    return {"train": {"num_epochs": epochs}, "experiment": experiment}


BUDGETS: dict[str, Budget] = {
    "paper": Budget(
        "paper",
        "robomimic's settings: low-dim 2000 epochs x 100 steps, rollouts every 50; "
        "image 600 epochs x 500 steps, rollouts every 20; 50 rollouts of horizon 400",
        {},
    ),
    "quick": Budget(
        "quick",
        "fits a 2-core CPU: low-dim BC 200 epochs (rollouts every 50), BCQ 100 (every 50), "
        "BC-RNN 50 (every 25), 100 steps each; image 2 epochs of 50 steps, rollouts after the "
        "last, no data workers; 50 rollouts of horizon 400",
        {
            "lowdim": {
                "bc": _schedule(200, 50),
                "bcq": _schedule(100, 50),
                "bc_rnn": _schedule(50, 25),
            },
            "image": {
                "*": _merge(_schedule(2, 2, steps=50), {"train": {"num_data_workers": 0}}),
            },
        },
    ),
    "long": Budget(
        "long",
        "background runs on a 2-core CPU (a cell resumes where it stopped): low-dim BC 400 "
        "epochs, BCQ 200, BC-RNN 200, 100 steps each, rollouts every 50; image as quick; 50 "
        "rollouts of horizon 400",
        {
            "lowdim": {
                "bc": _schedule(400, 50),
                "bcq": _schedule(200, 50),
                "bc_rnn": _schedule(200, 50),
            },
            "image": {
                "*": _merge(_schedule(2, 2, steps=50), {"train": {"num_data_workers": 0}}),
            },
        },
    ),
    "extended": Budget(
        "extended",
        "several background sessions on a 2-core CPU (a cell stopped with its session resumes "
        "from its last epoch): low-dim BC, BCQ and BC-RNN 600 epochs of 100 steps (about 4.5 h "
        "a BC-RNN cell, two at a time), rollouts every 50; image as quick; 50 rollouts of "
        "horizon 400",
        {
            "lowdim": {"*": _schedule(600, 50)},
            "image": {
                "*": _merge(_schedule(2, 2, steps=50), {"train": {"num_data_workers": 0}}),
            },
        },
    ),
    "smoke": Budget(
        "smoke",
        "pipeline check only: 2 epochs of 3 steps, batch 16, 2 rollouts of horizon 20",
        {
            obs: {
                "*": {
                    "train": {"num_epochs": 2, "batch_size": 16, "num_data_workers": 0},
                    "experiment": {
                        "epoch_every_n_steps": 3,
                        "validation_epoch_every_n_steps": 2,
                        "rollout": {"n": 2, "horizon": 20, "rate": 1},
                        "save": {"every_n_epochs": 2},
                    },
                }
            }
            for obs in OBS
        },
    ),
}


@dataclass(frozen=True)
class Cell:
    """One training run: a dataset (task and source), observations, algorithm, seed, subset."""

    dataset: str  # the dataset file's name, e.g. "lift-scripted"
    task: str
    source: str  # "scripted" | "operators"
    obs: str  # "lowdim" | "image"
    algo: str
    seed: int
    subset: str | None = None  # None (all demos) | "20_percent" | "50_percent"

    @property
    def row(self) -> str:
        """The table row: ``lift-scripted-lowdim``, ``lift-scripted-lowdim-20pct``."""
        suffix = "" if self.subset is None else f"-{self.subset.split('_')[0]}pct"
        return f"{self.dataset}-{self.obs}{suffix}"

    @property
    def key(self) -> str:
        """``row/algo/seedN``: the cell's name and result path under ``cells/``."""
        return f"{self.row}/{self.algo}/seed{self.seed}"

    @property
    def run_name(self) -> str:
        """robomimic's experiment name (its run folder under ``runs/``)."""
        return self.key.replace("/", "_")

    def names(self) -> list[str]:
        """What ``--only`` patterns match: ``row/algo`` and the row without the source
        (``lift-lowdim/bc`` names both sources' cells), then both with ``/seedN``."""
        short = self.dataset.rsplit("-", 1)[0]
        suffix = "" if self.subset is None else f"-{self.subset.split('_')[0]}pct"
        alias = f"{short}-{self.obs}{suffix}/{self.algo}"
        return [f"{self.row}/{self.algo}", alias, self.key, f"{alias}/seed{self.seed}"]

    def matches(self, patterns: list[str] | tuple[str, ...]) -> bool:
        """Whether one of the ``--only`` patterns (``fnmatch``: ``DATASET/ALGO``, or
        ``DATASET/ALGO/seedN`` for one seed) names it; a pattern without ``/`` means every
        algorithm, one without a seed every seed."""
        if not patterns:
            return True
        for pattern in patterns:
            full = pattern if "/" in pattern else f"{pattern}/*"
            names = self.names() if full.count("/") == 2 else self.names()[:2]
            if any(fnmatch.fnmatchcase(name, full) for name in names):
                return True
        return False

    def priority(self) -> tuple:
        """Run order: low-dim before images; Lift, Can, Square; full datasets before the
        subsets; the cheaper algorithms first (BC, BCQ, then BC-RNN, about 10x slower per step
        on a CPU), scripted before simulated operators, then seed."""
        algo_order = {"bc": 0, "bcq": 1, "bc_rnn": 2}
        return (
            self.obs == "image",
            TASK_ORDER.get(self.task, 9),
            self.subset is not None,
            self.subset or "",
            algo_order.get(self.algo, 9),
            self.source != "scripted",
            self.seed,
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def plan_cells(
    manifests: list[dict[str, Any]],
    seeds: int = 3,
    only: list[str] | tuple[str, ...] = (),
    algos: tuple[str, ...] = ALGOS,
) -> list[Cell]:
    """Every cell over the datasets present (their manifests), in run order. Image cells only
    for datasets with images."""
    cells = []
    for manifest in manifests:
        spec = manifest["spec"]
        obs_kinds = ("lowdim", "image") if spec.get("images") else ("lowdim",)
        for obs in obs_kinds:
            subsets: list[str | None] = [None]
            if spec["task"] in SUBSET_TASKS:
                subsets += list(SUBSETS)
            for subset in subsets:
                for algo in algos:
                    if subset is not None and algo not in SUBSET_ALGOS:
                        continue
                    for seed in range(1, seeds + 1):
                        cell = Cell(
                            spec["name"], spec["task"], spec["source"], obs, algo, seed, subset
                        )
                        if cell.matches(only):
                            cells.append(cell)
    return sorted(cells, key=Cell.priority)


def cell_config(cell: Cell, dataset_path: str, runs_dir: str, budget: Budget):
    """robomimic's config of a cell: the algorithm's defaults, the paper's settings for the
    observation kind, the dataset type and the algorithm, then the budget. Returns it locked."""
    import robomimic.scripts.generate_paper_configs as paper

    from ds4d.robomimic.train import build_config

    config = build_config(
        algo="bcq" if cell.algo == "bcq" else "bc", dataset=dataset_path, name=cell.run_name
    )
    hdf5_type = "low_dim" if cell.obs == "lowdim" else "image"
    if cell.obs == "lowdim":
        config = paper.modify_config_for_default_low_dim_exp(config)
    else:
        config = paper.modify_config_for_default_image_exp(config)
    modifier = {
        "bc": paper.modify_bc_config_for_dataset,
        "bc_rnn": paper.modify_bc_rnn_config_for_dataset,
        "bcq": paper.modify_bcq_config_for_dataset,
    }[cell.algo]
    config = modifier(
        config,
        task_name=ROBOMIMIC_TASK.get(cell.task, cell.task),
        dataset_type=DATASET_TYPES[cell.source],
        hdf5_type=hdf5_type,
    )
    if cell.source in NO_GMM_SOURCES and cell.algo in ("bc", "bc_rnn"):
        with config.algo.values_unlocked():
            config.algo.gmm.enabled = False
    prefix = "" if cell.subset is None else f"{cell.subset}_"
    settings = {
        # what generate_paper_configs' modify_config_for_dataset sets for lift/can/square
        "experiment": {
            "validate": True,
            "rollout": {"horizon": ROLLOUT_HORIZON, "n": ROLLOUT_N},
            # no videos (robomimic's template renders them); the log as a text file
            "render_video": False,
            "logging": {"terminal_output_to_txt": True, "log_tb": True, "log_wandb": False},
        },
        "train": {
            "data": dataset_path,
            "output_dir": runs_dir,
            "seed": cell.seed,
            "hdf5_filter_key": f"{prefix}train",
            "hdf5_validation_filter_key": f"{prefix}valid",
            "cuda": True,
        },
    }
    _merge(settings, budget.for_cell(cell.obs, cell.algo))
    with config.values_unlocked():
        config.update(settings)
    config.lock()
    return config
