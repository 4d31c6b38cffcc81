"""Table 2 and the learning curves from the finished cells of a sweep.

- ``table2.md``: success rate (%) per dataset and algorithm, mean +- std over seeds (each seed's
  value is robomimic's convention: the best evaluation over training), the reference beside it,
  the budget, the dataset's source and the ds4d ``env_version``; then the 20% / 50% subsets and
  every cell;
- ``table2.csv``: the same numbers, one row per dataset x subset x algorithm;
- ``figures/<dataset>.png`` and ``.svg``: success rate against epoch, one line per algorithm
  (mean over seeds, a band of +- std), the subsets dashed; matplotlib's Agg backend.
"""

from __future__ import annotations

import csv
import datetime
import textwrap
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from ds4d.experiments.cells import (
    ALGO_LABELS,
    ALGOS,
    OBS_LABELS,
    TASK_LABELS,
    TASK_ORDER,
    Budget,
)

#: The seed paper's Table 2 (success %, mean, std over 3 seeds; human demonstrations from six
#: operators on the master).
SEED_PAPER = {
    ("lift", "lowdim"): {"bc": (100.0, 0.0), "bc_rnn": (100.0, 0.0), "bcq": (100.0, 0.0)},
    ("pick_place_can", "image"): {"bc": (96.6, 2.3), "bc_rnn": (99.3, 1.1), "bcq": (100.0, 0.0)},
    ("nut_assembly_square", "lowdim"): {
        "bc": (83.2, 5.0),
        "bc_rnn": (92.0, 3.5),
        "bcq": (24.3, 5.0),
    },
    ("nut_assembly_square", "image"): {
        "bc": (57.8, 5.3),
        "bc_rnn": (74.0, 0.0),
        "bcq": (39.3, 1.2),
    },
}
#: robomimic's proficient-human datasets, low-dim BC-RNN (robomimic paper).
ROBOMIMIC_PH = {
    ("lift", "lowdim", "bc_rnn"): 100.0,
    ("pick_place_can", "lowdim", "bc_rnn"): 100.0,
    ("nut_assembly_square", "lowdim", "bc_rnn"): 84.0,
}
#: The seed paper's subsets: Lift low-dim stays at 100% on 20% and 50%.
SEED_PAPER_SUBSETS = {
    ("lift", "lowdim", "20_percent"): 100.0,
    ("lift", "lowdim", "50_percent"): 100.0,
}


def reference(task: str, obs: str, algo: str, subset: str | None) -> tuple[str, str]:
    """The published value of a cell group and where it is from (``("", "")`` when none)."""
    if subset is not None:
        value = SEED_PAPER_SUBSETS.get((task, obs, subset))
        if value is not None:
            return f"{value:.1f}", "seed paper"
        return "", ""
    if (task, obs) in SEED_PAPER:
        mean, std = SEED_PAPER[(task, obs)][algo]
        return f"{mean:.1f} +- {std:.1f}", "seed paper Table 2"
    if (task, obs, algo) in ROBOMIMIC_PH:
        return f"{ROBOMIMIC_PH[(task, obs, algo)]:.1f}", "robomimic PH"
    return "", ""


def _group(results: list[dict[str, Any]]) -> dict[tuple, list[dict[str, Any]]]:
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in results:
        c = r["cell"]
        groups[(c["dataset"], c["task"], c["source"], c["obs"], c["subset"], c["algo"])].append(r)
    return groups


def _stats(values: list[float]) -> tuple[float, float]:
    """Mean and standard deviation (numpy's, ddof 0) in percent."""
    a = 100.0 * np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std())


def _source_label(source: str) -> str:
    return "scripted expert" if source == "scripted" else "SIMULATED MTM operators"


def _revisions(group: list[dict[str, Any]]) -> str:
    """The expert's (or the operators' plan's) revisions the group's cells were trained on, as
    their dataset specs keep them ("" for cells from before the spec was kept)."""
    found = {
        r["dataset_spec"]["expert_revision"]
        for r in group
        if isinstance(r.get("dataset_spec"), dict) and "expert_revision" in r["dataset_spec"]
    }
    return " ".join(str(v) for v in sorted(found))


def _with_revision(source: str, kind: str, revisions: set[str]) -> str:
    """``source`` with the revision of what made the data: "expert revision 3" (scripted) or
    "plan revision 1" (simulated operators); mixed revisions in one row are named as such."""
    if not revisions:
        return source
    what = "expert" if kind == "scripted" else "plan"
    if len(revisions) == 1:
        return f"{source}, {what} revision {next(iter(revisions))}"
    return f"{source}, MIXED {what} revisions {', '.join(sorted(revisions))}"


def _row_order(key: tuple) -> tuple:
    dataset, task, source, obs, subset = key
    return (obs == "image", TASK_ORDER.get(task, 9), source != "scripted", subset or "")


def table_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One tidy row per dataset x observations x subset x algorithm."""
    rows = []
    for (dataset, task, source, obs, subset, algo), group in sorted(
        _group(results).items(),
        key=lambda kv: (_row_order(kv[0][:5]), ALGOS.index(kv[0][5]) if kv[0][5] in ALGOS else 9),
    ):
        best = [r["success_max"] for r in group if r.get("success_max") is not None]
        last = [r["success_last"] for r in group if r.get("success_last") is not None]
        ref, ref_source = reference(task, obs, algo, subset)
        mean, std = _stats(best) if best else (float("nan"), float("nan"))
        last_mean, last_std = _stats(last) if last else (float("nan"), float("nan"))
        rows.append(
            {
                "budget": group[0]["budget"],
                "dataset": f"{TASK_LABELS.get(task, task)} ({OBS_LABELS.get(obs, obs)})",
                "dataset_file": dataset,
                "task": task,
                "obs": obs,
                # the dataset's own description (its gripper rule, noise) where the cell has it
                "source": group[0].get("dataset_source") or _source_label(source),
                "subset": subset or "all",
                "demos": group[0].get("dataset_demos"),
                "algo": ALGO_LABELS.get(algo, algo),
                "n_seeds": len(best),
                "seeds": " ".join(str(r["cell"]["seed"]) for r in group),
                "success_mean": round(mean, 2),
                "success_std": round(std, 2),
                "success_last_mean": round(last_mean, 2),
                "success_last_std": round(last_std, 2),
                "epochs": max(r["num_epochs"] for r in group),
                "reference": ref,
                "reference_source": ref_source,
                "env_version": " ".join(sorted({r["env_version"] for r in group})),
                "source_kind": source,
                "dataset_revision": _revisions(group),
            }
        )
    return rows


def write_report(out: Path, budget: Budget) -> list[Path]:
    """Writes ``table2.md``, ``table2.csv`` and the figures from ``OUT/cells``; returns the
    paths written."""
    from ds4d.experiments.sweep import load_results

    out = Path(out)
    results = [r for r in load_results(out) if r.get("budget") == budget.name]
    rows = table_rows(results)
    csv_path = out / "table2.csv"
    fields = list(rows[0].keys()) if rows else ["budget"]
    tmp = csv_path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(csv_path)
    md_path = out / "table2.md"
    tmp = md_path.with_suffix(".md.tmp")
    tmp.write_text(_markdown(results, rows, budget))
    tmp.replace(md_path)
    return [md_path, csv_path, *write_figures(out, results, budget)]


def _markdown(results: list[dict[str, Any]], rows: list[dict[str, Any]], budget: Budget) -> str:
    versions = sorted({r["env_version"] for r in results})
    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    lines = [
        "# Table 2 in ds4d: BC, BC-RNN and BCQ on ds4d demonstrations, evaluated in ds4d",
        "",
        # a non-paper label carries the description already
        f"**{budget.label()}.**" + (f" {budget.description}." if budget.name == "paper" else ""),
        "",
        f"ds4d env_version: {', '.join(versions) or '-'}; {len(results)} cells; written {now}.",
        "",
        "Success rate (%) over 50 rollouts of horizon 400 in ds4d (unless the budget says "
        "otherwise), mean +- std (numpy, ddof 0) over seeds; each seed's value is the best "
        "evaluation during training (robomimic's convention; the last evaluation is in "
        "table2.csv). robomimic 0.3.0's algorithms with the settings of its "
        "generate_paper_configs.py (scripted data: its PH settings with the GMM heads off, "
        "simulated operators: MH). "
        "SIMULATED operators are model stand-ins, not people.",
        "",
        "| dataset | source | demos | BC | BC-RNN | BCQ | reference (BC / BC-RNN / BCQ) |",
        "|---|---|---|---|---|---|---|",
    ]
    # one table row per dataset file, observations and subset, labelled by its first cell: the
    # cells of one dataset may describe its source differently (older cells carry none)
    by_row: dict[tuple, dict[str, dict[str, Any]]] = defaultdict(dict)
    for row in rows:
        by_row[(row["dataset_file"], row["obs"], row["subset"])].setdefault(row["algo"], row)

    def cell(algos: dict[str, dict[str, Any]], algo: str) -> str:
        row = algos.get(algo)
        if not row or not row["n_seeds"]:
            return ""
        return f"{row['success_mean']:.1f} +- {row['success_std']:.1f} (n={row['n_seeds']})"

    def ref(first: dict[str, Any], algo: str) -> str:
        # every algorithm's published value, whether or not its cells have run
        subset = None if first["subset"] == "all" else first["subset"]
        value, source = reference(first["task"], first["obs"], algo, subset)
        return f"{value} ({source})" if value else "-"

    subset_lines = []
    for (_, _, subset), algos in by_row.items():
        first = next(iter(algos.values()))
        label, demos = first["dataset"], first["demos"]
        revisions = {v for row in algos.values() for v in row["dataset_revision"].split()}
        source = _with_revision(first["source"], first["source_kind"], revisions)
        if subset == "all":
            refs = " / ".join(ref(first, a) for a in ALGO_LABELS)
            lines.append(
                f"| {label} | {source} | {demos} | {cell(algos, 'BC')} | "
                f"{cell(algos, 'BC-RNN')} | {cell(algos, 'BCQ')} | {refs} |"
            )
        else:
            subset_lines.append(
                f"| {label} | {source} | {subset} | {cell(algos, 'BC-RNN')} | "
                f"{ref(first, 'bc_rnn')} |"
            )
    if subset_lines:
        lines += [
            "",
            "## Dataset size: the 20% and 50% subsets (BC-RNN, robomimic's filter keys "
            "`20_percent_train` / `50_percent_train`)",
            "",
            "| dataset | source | subset | BC-RNN | reference |",
            "|---|---|---|---|---|",
            *subset_lines,
        ]
    lines += [
        "",
        "## Every cell",
        "",
        "| cell | best % (epoch) | last % | epochs x steps | rollouts | wall s | device |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in sorted(results, key=lambda r: r["key"]):
        best = "-" if r["success_max"] is None else f"{100 * r['success_max']:.0f}"
        last = "-" if r["success_last"] is None else f"{100 * r['success_last']:.0f}"
        # cells from before the batched rollouts carry no rollout_batch: robomimic's loop
        batch = int(r.get("rollout_batch", 1))
        served = f", {batch} a call" if batch > 1 else ", one by one"
        lines.append(
            f"| {r['key']} | {best} ({r['best_epoch']}) | {last} | {r['num_epochs']} x "
            f"{r['epoch_every_n_steps']} | {r['rollout_n']} x {r['rollout_horizon']} every "
            f"{r['rollout_rate']}{served} | {r['wall_s']:.0f} | {r['device']} |"
        )
    lines.append("")
    return "\n".join(lines)


def _curve(group: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Epochs evaluated by every seed, mean and std of success (%)."""
    per_seed = [
        {e["epoch"]: 100.0 * e["Success_Rate"] for e in r["curve"] if "Success_Rate" in e}
        for r in group
    ]
    epochs = sorted(set.intersection(*(set(s) for s in per_seed))) if per_seed else []
    if not epochs:
        return np.array([]), np.array([]), np.array([])
    values = np.array([[s[e] for e in epochs] for s in per_seed])
    return np.array(epochs), values.mean(axis=0), values.std(axis=0)


def write_figures(out: Path, results: list[dict[str, Any]], budget: Budget) -> list[Path]:
    """One learning-curve figure per dataset (PNG and SVG) under ``OUT/figures``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    by_dataset: dict[tuple, dict[tuple, list]] = defaultdict(lambda: defaultdict(list))
    for r in results:
        c = r["cell"]
        by_dataset[(c["dataset"], c["task"], c["source"], c["obs"])][
            (c["algo"], c["subset"])
        ].append(r)
    written = []
    colors = {"bc": "tab:blue", "bc_rnn": "tab:orange", "bcq": "tab:green"}
    # hollow and of different shapes, so that curves on the same points (every image cell's
    # single 0 % evaluation) all show
    markers = {"bc": "o", "bc_rnn": "s", "bcq": "^"}
    styles = {None: "-", "50_percent": "--", "20_percent": ":"}
    for (dataset, task, source, obs), lines in sorted(by_dataset.items()):
        fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
        last_epoch = max(int(r.get("num_epochs", 0)) for group in lines.values() for r in group)
        for (algo, subset), group in sorted(
            lines.items(), key=lambda kv: (ALGOS.index(kv[0][0]), kv[0][1] or "")
        ):
            epochs, mean, std = _curve(group)
            if epochs.size == 0:
                continue
            label = ALGO_LABELS.get(algo, algo)
            if subset is not None:
                label += f" ({subset.split('_')[0]}% of demos)"
            label += f", n={len(group)}"
            color = colors.get(algo, "tab:gray")
            ax.plot(
                epochs,
                mean,
                styles.get(subset, "-"),
                color=color,
                marker=markers.get(algo, "o"),
                ms=5,
                mfc="none",
                label=label,
            )
            ax.fill_between(epochs, mean - std, mean + std, color=color, alpha=0.15)
        ax.set_xlabel("epoch")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-3, 103)
        # from epoch 0 to the cells' last, in whole epochs (one evaluation alone otherwise gets
        # an axis of fractional epochs around it)
        ax.set_xlim(0, max(last_epoch, 1) * 1.03)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        title = f"{TASK_LABELS.get(task, task)} ({OBS_LABELS.get(obs, obs)}), "
        title += _source_label(source) + ("" if source == "scripted" else " (not people)")
        # the budget's label is long: wrapped to the axes' width, so none of it is cut off
        label = "\n".join(textwrap.wrap(budget.label(), 95))
        ax.set_title(f"{title}\n{label}", fontsize=8)
        fig.tight_layout()
        for ext in ("png", "svg"):
            path = figures / f"{dataset}-{obs}.{ext}"
            fig.savefig(path)
            written.append(path)
        plt.close(fig)
    return written
