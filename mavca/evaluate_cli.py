"""`python -m mavca.evaluation`: evaluate a policy file or APF-CATF on chosen scenarios.

    python -m mavca.evaluation --policy data/models/cpu/policy.zip --scenarios TL1 FP \\
        --speeds 2.0 3.5 --trials 10 --workers 2 --out-root runs/eval
    python -m mavca.evaluation --method apf --scenarios PG --speeds 3.5 --trials 1
    python -m mavca.evaluation --method apf_est --policy data/models/cpu/policy.zip \\
        --scenarios TL1 --speeds 2.0 --trials 3     # APF-CATF on the policy's estimated depth

It calls `mavca.evaluation.run_grid`, the code path of the pipeline's evaluate stage, so the
rows it writes (`<out-root>/<method>_<scenario>_v<speed>.csv`, trajectories beside them) are
those of Table I; cells already flown there with the same policy are reused. It prints the
success-rate table of `mavca.metrics.summarize`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from mavca import cli

DEFAULT_OUT_ROOT = Path("runs") / "eval"
DEFAULT_SPEEDS = (2.0, 3.0, 3.5)  # Table I's


def parser() -> argparse.ArgumentParser:
    """The command line of `python -m mavca.evaluation`."""
    from mavca.evaluation import METHODS, evaluation_scenarios

    p = argparse.ArgumentParser(
        prog="python -m mavca.evaluation",
        description="Fly noisy trials of a policy (or APF-CATF) and print the SR table.",
        epilog="example: python -m mavca.evaluation --method apf --scenarios PG --speeds 3.5 "
        "--trials 1",
    )
    p.add_argument(
        "--policy",
        help="a saved SB3 policy (.zip): method sac flies it, apf_est uses its depth encoder "
        "(default method: sac)",
    )
    p.add_argument(
        "--method", default=None, help=f"{' or '.join(METHODS)} (default: sac with --policy)"
    )
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=["TL1"],
        metavar="NAME",
        help=f"one or more of {', '.join(evaluation_scenarios())} (default: TL1)",
    )
    p.add_argument(
        "--speeds",
        nargs="+",
        default=[str(v) for v in DEFAULT_SPEEDS],
        metavar="V",
        help="requested speeds [m/s] (default: 2.0 3.0 3.5)",
    )
    p.add_argument("--trials", type=int, default=10, help="noisy trials per cell (10)")
    p.add_argument(
        "--seed", type=int, default=0, help="first trial seed: trial k flies seed + k (default 0)"
    )
    p.add_argument(
        "--no-trajectories", action="store_true", help="write the rows only, no trajectory files"
    )
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument(
        "--out-root",
        default=str(DEFAULT_OUT_ROOT),
        help=f"folder of the results CSVs and trajectories (default {DEFAULT_OUT_ROOT})",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    cli.add_debug_flag(p)
    return p


def main(argv: list[str] | None = None) -> pd.DataFrame:
    """Parse `argv`, fly the grid, print and return the summary table. A bad scenario, speed
    or method is a ValueError naming the valid ones (one line through `run`)."""
    from mavca import evaluation, metrics

    args = parser().parse_args(argv)
    method = evaluation.check_method(args.method or "sac")
    if method in evaluation.POLICY_METHODS and not args.policy:
        raise ValueError(f"give --policy PATH (method {method}) or --method apf")
    if method == "apf" and args.policy:
        raise ValueError("--policy is for methods sac and apf_est; --method apf needs none")
    scenarios = [evaluation.check_scenario(s) for s in args.scenarios]
    speeds = [_speed(v) for v in args.speeds]
    for name in ("trials", "workers"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be an integer >= 1, got {getattr(args, name)}")
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    if args.policy and not Path(args.policy).is_file():
        raise ValueError(f"--policy {args.policy}: no such file")
    out = Path(args.out_root)
    trials = evaluation.run_grid(
        [method],
        scenarios,
        speeds,
        n_trials=args.trials,
        seed=args.seed,
        policy=args.policy,
        save_trajectories=not args.no_trajectories,
        workers=args.workers,
        out_dir=out,
        progress=not args.no_progress,
    )
    table = metrics.summarize(trials)
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        print(table.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    print(f"results in {out}")
    return table


def _speed(text: str) -> float:
    from mavca.evaluation import check_speed

    try:
        return check_speed(float(text))
    except ValueError:
        raise ValueError(
            f"--speeds: {text!r} is not a speed; valid: positive numbers [m/s], "
            f"Table I's are {' '.join(map(str, DEFAULT_SPEEDS))}"
        ) from None


def run(argv: list[str] | None = None) -> int:
    """The entry point: `main` with mavca.cli's one-line errors; returns the exit status."""
    return cli.run(main, sys.argv[1:] if argv is None else argv, "mavca.evaluation")
