"""The seed paper's Table 2 in ds4d, as one reproducible experiment: BC, BC-RNN and BCQ
(robomimic 0.3.0's own algorithms and the robomimic paper's settings) trained on ds4d's
demonstrations and evaluated in ds4d.

    python -m ds4d.experiments datasets --out DATA [--small]
    python -m ds4d.experiments table2 --out OUT --datasets DATA [--budget quick|paper]
        [--address RAY_ADDRESS] [--only DATASET/ALGO ...] [--seeds N]

Modules: ``datasets`` (the datasets, from seeds, with the ``ds4d`` binary), ``cells`` (the
cells, budgets and robomimic configs), ``sweep`` (Ray tasks, one result file per cell,
resuming), ``report`` (``table2.md``, ``table2.csv``, the learning curves), ``gmm`` (what a
GMM policy's mixture does at a grasp). How to run it and
what the budgets mean: ``docs/table2.md``.
"""

from ds4d.experiments.cells import ALGOS, BUDGETS, Budget, Cell, cell_config, plan_cells
from ds4d.experiments.datasets import DatasetSpec, all_specs, check_dataset, generate_all
from ds4d.experiments.report import write_report
from ds4d.experiments.sweep import load_results, run_cell, run_sweep

__all__ = [
    "ALGOS",
    "BUDGETS",
    "Budget",
    "Cell",
    "DatasetSpec",
    "all_specs",
    "cell_config",
    "check_dataset",
    "generate_all",
    "load_results",
    "plan_cells",
    "run_cell",
    "run_sweep",
    "write_report",
]
