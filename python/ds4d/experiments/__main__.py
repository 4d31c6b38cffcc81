"""``python -m ds4d.experiments``: the Table 2 experiment's commands.

datasets --out DIR [--small] [--demos N] [--only NAME ...] [--no-images] [--action-noise STD]
    [--gripper-action robosuite|target] [--ds4d BIN]
    regenerates every dataset from seeds (complete ones are kept)
table2 --out DIR [--datasets DIR] [--budget quick|long|extended|paper|smoke] [--address RAY_ADDRESS]
    [--only DATASET/ALGO ...] [--seeds N] [--num-cpus N] [--threads-per-cell N] [--rollout-batch N]
    runs every cell without a result (one Ray task each) and writes the report
report --out DIR
    rewrites table2.md, table2.csv and the figures from the finished cells
gmm CHECKPOINT --dataset H5 [--filter-key KEY] [--json]
    a GMM policy's closing modes' weight at the dataset's hover and holding states
trim --datasets DIR --out DIR2 [--only NAME ...] [--keep-steps K]
    copies of the datasets whose demos end at their first success (K steps into it)
episodes ROLLOUTS.hdf5 [MORE.hdf5 ...] [--object-symmetry-deg D] [--json]
    what each recorded rollout's hand and object did at its first close (eval --dataset_obs)
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import sys
from pathlib import Path

from ds4d.experiments.cells import BUDGETS


def _datasets(args: argparse.Namespace) -> int:
    from ds4d.experiments.datasets import all_specs, find_ds4d, generate_all, write_index

    specs = all_specs(
        small=args.small,
        demos=args.demos,
        images=not args.no_images,
        action_noise=args.action_noise,
        gripper_action=args.gripper_action,
    )
    if args.only:
        specs = [s for s in specs if any(fnmatch.fnmatchcase(s.name, p) for p in args.only)]
        if not specs:
            print(f"no dataset matches {args.only}", file=sys.stderr)
            return 2
    try:
        ds4d_bin = find_ds4d(args.ds4d)
    except FileNotFoundError as error:
        print(error, file=sys.stderr)
        return 2
    out = Path(args.out)
    manifests, unavailable = generate_all(out, ds4d_bin, specs, force=args.force)
    write_index(out, manifests, unavailable, made=[s.name for s in specs])
    for name, reason in unavailable.items():
        print(f"not made: {name}: {reason}")
    return 0


def _table2(args: argparse.Namespace) -> int:
    from ds4d.experiments.sweep import run_sweep

    out = Path(args.out)
    datasets = Path(args.datasets) if args.datasets else out / "datasets"
    try:
        failures = run_sweep(
            out,
            datasets,
            BUDGETS[args.budget],
            address=args.address,
            only=args.only or (),
            seeds=args.seeds,
            num_cpus=args.num_cpus,
            gpus_per_cell=args.gpus_per_cell,
            threads_per_cell=args.threads_per_cell,
            rollout_batch=args.rollout_batch,
        )
    except KeyboardInterrupt:
        print(f"table2: interrupted; the finished cells are in {out / 'cells'}", file=sys.stderr)
        return 130
    if failures:
        print(f"{failures} cells failed: their tracebacks are in {out / 'failed'}", file=sys.stderr)
        return 1
    return 0


def _report(args: argparse.Namespace) -> int:
    import json as _json

    from ds4d.experiments.report import write_report

    out = Path(args.out)
    marker = out / "sweep.json"
    if not marker.exists():
        print(f"{out} holds no sweep (no sweep.json)", file=sys.stderr)
        return 2
    budget = BUDGETS[_json.loads(marker.read_text())["budget"]]
    for path in write_report(out, budget):
        print(path)
    return 0


def _gmm(args: argparse.Namespace) -> int:
    import json as _json

    from ds4d.experiments.gmm import GmmProbeError, format_report, mixture_at_grasp

    try:
        # robomimic prints its banners to stdout: keep stdout for the result
        with contextlib.redirect_stdout(sys.stderr):
            result = mixture_at_grasp(args.checkpoint, args.dataset, args.filter_key)
    except GmmProbeError as error:
        print(f"gmm: {error}", file=sys.stderr)
        return 2
    print(_json.dumps(result, indent=2) if args.json else format_report(result))
    return 0


def _episodes(args: argparse.Namespace) -> int:
    import json as _json

    from ds4d.experiments.episodes import EpisodesError, account, format_account

    try:
        result = account(args.rollouts, args.object_symmetry_deg)
    except EpisodesError as error:
        print(f"episodes: {error}", file=sys.stderr)
        return 2
    print(_json.dumps(result, indent=2) if args.json else format_account(result))
    return 0


def _trim(args: argparse.Namespace) -> int:
    from ds4d.experiments.trim import TrimError, trim_folder

    try:
        trim_folder(Path(args.datasets), Path(args.out), args.only or (), args.keep_steps)
    except (TrimError, OSError) as error:
        print(f"trim: {error}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ds4d.experiments",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("datasets", help="regenerate every dataset from seeds")
    p.add_argument("--out", required=True, help="folder of the datasets")
    p.add_argument(
        "--small",
        action="store_true",
        help="20 scripted demos, 3 trials per simulated operator (a quick try)",
    )
    p.add_argument("--demos", type=int, help="demonstrations per dataset (overrides the counts)")
    p.add_argument(
        "--only",
        nargs="+",
        action="extend",
        help="dataset names or patterns (lift-scripted, lift-*)",
    )
    p.add_argument("--no-images", action="store_true", help="low-dim observations only")
    p.add_argument(
        "--action-noise",
        type=float,
        default=0.0,
        metavar="STD",
        help="noise on the scripted expert's executed arm actions (ds4d record --action-noise; "
        "default 0: none)",
    )
    p.add_argument(
        "--gripper-action",
        choices=("robosuite", "target"),
        default="robosuite",
        help="the datasets' gripper rule (ds4d record --gripper-action, the studies' "
        "[study] gripper_action; default robosuite: robosuite's sign rule, the expert's "
        "openings and the operators' pinch as its grasp toggle; rollouts read it from env_args)",
    )
    p.add_argument("--force", action="store_true", help="regenerate complete datasets too")
    p.add_argument("--ds4d", help="the ds4d binary (default: $DS4D_BIN, target/release/ds4d)")
    p.set_defaults(func=_datasets)

    p = sub.add_parser("table2", help="run the sweep and write table2.md, table2.csv, figures")
    p.add_argument("--out", required=True, help="folder of the results")
    p.add_argument("--datasets", help="folder of the datasets (default OUT/datasets)")
    p.add_argument(
        "--budget",
        choices=sorted(BUDGETS),
        default="quick",
        help="quick (this 2-core machine, the default), long (a background session here: "
        "BC-RNN 200 epochs), paper (robomimic's epochs) or smoke (a pipeline check)",
    )
    p.add_argument("--address", help="an existing Ray cluster (default: a local Ray)")
    p.add_argument(
        "--only",
        nargs="+",
        action="extend",
        help="cells to run: DATASET/ALGO patterns, e.g. lift-lowdim/bc_rnn, "
        "'lift-scripted-lowdim-20pct/*', 'can-*-image', one seed: "
        "'lift-lowdim/bc/seed1' (repeatable)",
    )
    p.add_argument("--seeds", type=int, default=3, help="seeds per cell (1..N, default 3)")
    p.add_argument(
        "--num-cpus", type=int, help="cells at once on a local Ray (default: the CPU count)"
    )
    p.add_argument(
        "--threads-per-cell",
        type=int,
        default=1,
        help="torch threads (and Ray CPUs) per cell (default 1: cells side by side; the "
        "CPU count: one cell at a time, finishing sooner)",
    )
    p.add_argument(
        "--rollout-batch",
        type=int,
        default=10,
        help="evaluation episodes one policy call serves (default 10: an image policy's "
        "rollouts 2.4x (BC) to 54x (BCQ) faster on a CPU; 1: robomimic's one-by-one loop)",
    )
    p.add_argument(
        "--gpus-per-cell",
        type=float,
        help="GPU share per cell (default: 1 for image, 0.25 for low-dim cells when "
        "the cluster has GPUs, else 0)",
    )
    p.set_defaults(func=_table2)

    p = sub.add_parser("report", help="rewrite the report from the finished cells")
    p.add_argument("--out", required=True)
    p.set_defaults(func=_report)

    p = sub.add_parser(
        "gmm", help="a GMM policy's closing modes' weight at hover and holding states"
    )
    p.add_argument("checkpoint", help="a robomimic BC or BC-RNN checkpoint with a GMM head")
    p.add_argument("--dataset", required=True, help="a robomimic low-dim dataset (Lift-like)")
    p.add_argument("--filter-key", help="only the demos of this mask (default: all)")
    p.add_argument("--json", action="store_true", help="the result as JSON")
    p.set_defaults(func=_gmm)

    p = sub.add_parser("trim", help="copies of the datasets whose demos end at their first success")
    p.add_argument("--datasets", required=True, help="folder of the datasets (datasets --out)")
    p.add_argument("--out", required=True, help="folder of the trimmed copies")
    p.add_argument(
        "--only", nargs="+", action="extend", help="dataset names or patterns (lift-operators)"
    )
    p.add_argument(
        "--keep-steps",
        type=int,
        default=1,
        help="steps of each demo kept from its first success on (default 1: it ends there; "
        "ds4d records until the success held success_hold_steps, 10)",
    )
    p.set_defaults(func=_trim)

    p = sub.add_parser(
        "episodes", help="what each recorded rollout's hand and object did at its first close"
    )
    p.add_argument(
        "rollouts",
        nargs="+",
        help="rollouts of ds4d.robomimic.eval --dataset_path OUT --dataset_obs (their "
        "medians pooled)",
    )
    p.add_argument(
        "--object-symmetry-deg",
        type=float,
        default=90.0,
        help="the object's yaw symmetry the yaw error is folded by (default 90: Lift's cube)",
    )
    p.add_argument("--json", action="store_true", help="the result as JSON")
    p.set_defaults(func=_episodes)

    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
