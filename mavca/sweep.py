"""Several training seeds of one profile: train each, ship each, evaluate each (issue 13).

    python -m mavca.sweep --profile cpu --seeds 0 1 2 [--backend process|ray] [--address ADDR]
                          [--stage train|evaluate|all] [--workers N] [--out-root DIR]

Training seed K of profile P lives in three places:

- runs/P/seed_K/                   the training run (mavca.train; checkpoints, logs; not committed)
- data/models/P/seeds/seed_K/      its shipped policy (mavca.models.ship)
- data/results/P/seeds/seed_K/     its evaluation on the profile's grid (pipeline.evaluate:
                                   scenarios, speeds, n_trials), method "sac", no trajectories

Both stages resume: a seed whose shipped model has the profile's total_steps is not trained
again (an interrupted one continues from its last checkpoint), and only the trials not yet in a
seed's results are flown. With `backend="process"` seeds train one after another in this
process and trials fly in worker processes; with "ray" each seed's training and each trial is a
Ray task, on a local instance or on the cluster at `address` (`ray start --head` there). Either
way a trial's row is the same (only its wall time differs).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from mavca import cli
from mavca.profiles import (
    PROFILE_NAMES,
    Profile,
    ProfileSource,
    check_profile_name,
    check_training_seeds,
    load_profile,
)

ROOT = Path(__file__).resolve().parent.parent
STAGES = ("train", "evaluate", "all")


def run_dir(runs_root: str | Path, seed: int) -> Path:
    """runs/<profile>/seed_<K>: the training run of seed K."""
    return Path(runs_root) / f"seed_{seed}"


def model_dir(models_root: str | Path, seed: int) -> Path:
    """data/models/<profile>/seeds/seed_<K>: the shipped policy of seed K."""
    return Path(models_root) / "seeds" / f"seed_{seed}"


def results_dir(results_root: str | Path, seed: int) -> Path:
    """data/results/<profile>/seeds/seed_<K>: the evaluation of seed K's policy."""
    return Path(results_root) / "seeds" / f"seed_{seed}"


def is_trained(profile: Profile, models_root: str | Path, seed: int) -> bool:
    """True when seed K's shipped model is a finished run of this profile's length and of the
    same hyperparameters (a model shipped before the profile changed is trained again)."""
    from mavca import models
    from mavca.checkpoints import profile_differences
    from mavca.profiles import with_changes

    shipped = model_dir(models_root, seed)
    info = models.info(shipped)
    finished = (
        models.has_policy(shipped)
        and info.get("seed") == seed
        and info.get("total_steps") == profile.total_steps
        and info.get("num_timesteps", -1) >= profile.total_steps
    )
    if not finished or not (shipped / "profile.yaml").is_file():
        return False
    return not profile_differences(shipped / "profile.yaml", with_changes(profile, seed=seed))


def missing_models(models_root: str | Path, seeds: Sequence[int]) -> list[int]:
    """The seeds that have no shipped policy under `models_root`."""
    from mavca import models

    return [k for k in seeds if not models.has_policy(model_dir(models_root, k))]


def _train_one(profile: Profile, seed: int, run: str, dest: str, progress: bool) -> str:
    """Train (resuming) and ship one seed; runs in this process or as a Ray task."""
    from mavca import models
    from mavca.train import train

    train(profile, run, resume=True, seed=seed, progress_bar=progress)
    return str(models.ship(run, dest, profile.name))


def train_seeds(
    profile: ProfileSource,
    seeds: Sequence[int],
    runs_root: str | Path,
    models_root: str | Path,
    backend: str = "process",
    address: str | None = None,
    workers: int | None = None,
) -> dict[int, Path]:
    """Train and ship every seed not yet trained; {seed: shipped policy.zip} of all of them.

    backend "ray": one task per seed, of the profile's env.n_envs CPUs (and a GPU for device
    "cuda"), on a local instance of max(`workers`, n_envs) CPUs (default: all of them) or the
    cluster at `address`.
    """
    from mavca import evaluation

    spec = load_profile(profile)
    seeds = check_training_seeds(list(seeds), "seeds")
    evaluation.check_backend(backend)
    todo = [k for k in seeds if not is_trained(spec, models_root, k)]
    for k in sorted(set(seeds) - set(todo)):
        print(f"seed {k}: trained, shipped in {model_dir(models_root, k)}")
    jobs = {
        k: (str(run_dir(runs_root, k).resolve()), str(model_dir(models_root, k).resolve()))
        for k in todo
    }
    if backend == "process":
        for k, (run, dest) in jobs.items():
            print(f"seed {k}: training into {run}", flush=True)
            _train_one(spec, k, run, dest, True)
    elif jobs:
        cpus = max(spec.env.n_envs, 1)
        local = None if workers is None else max(workers, cpus)
        with evaluation.ray_session(address, local) as ray:
            gpus = 1 if spec.device == "cuda" else 0
            task = ray.remote(num_cpus=cpus, num_gpus=gpus)(_train_one)
            refs = {k: task.remote(spec, k, run, dest, False) for k, (run, dest) in jobs.items()}
            print(f"seeds {list(refs)}: training as Ray tasks of {cpus} CPU(s)", flush=True)
            ray.get(list(refs.values()))
    return {k: model_dir(models_root, k) / "policy.zip" for k in seeds}


def evaluate_seeds(
    profile: ProfileSource,
    seeds: Sequence[int],
    models_root: str | Path,
    results_root: str | Path,
    backend: str = "process",
    address: str | None = None,
    workers: int | None = None,
    scenarios: Sequence[str] | None = None,
    speeds: Sequence[float] | None = None,
    n_trials: int | None = None,
    seed: int | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Fly the evaluation grid with each seed's shipped policy (method "sac", no
    trajectories) into results_dir(results_root, K); the rows of every seed, with a column
    `training_seed`. A seed without a shipped policy is skipped with a message.

    scenarios, speeds, n_trials, seed (first trial seed), workers: default the profile's
    pipeline.evaluate values.
    """
    from mavca import evaluation

    spec = load_profile(profile)
    seeds = check_training_seeds(list(seeds), "seeds")
    grid = spec.pipeline.evaluate
    workers = int(workers if workers is not None else grid.get("workers", 1))
    kwargs = dict(
        n_trials=int(n_trials if n_trials is not None else grid.get("n_trials", 10)),
        seed=int(seed if seed is not None else grid.get("seed", 0)),
        workers=workers,
        progress=progress,
        save_trajectories=False,
        backend=evaluation.check_backend(backend),
        ray_address=address,
    )
    scenarios = list(scenarios if scenarios is not None else grid["scenarios"])
    speeds = list(speeds if speeds is not None else grid["speeds"])
    frames = []
    with evaluation.keep_ray():  # "ray": started once, at the first seed with trials to fly
        for k in seeds:
            frames += _evaluate_one(spec, k, models_root, results_root, scenarios, speeds, kwargs)
    if not frames:
        return pd.DataFrame(columns=[*evaluation.COLUMNS, "training_seed"])
    return pd.concat(frames, ignore_index=True)


def _evaluate_one(spec, k, models_root, results_root, scenarios, speeds, kw) -> list:
    """[seed k's rows], or [] with a message when it has no shipped policy."""
    from mavca import evaluation, models

    policy = models.policy_path(model_dir(models_root, k))
    if not policy.exists():
        print(
            f"seed {k}: no shipped policy at {policy}, not evaluated "
            f"(train it: python -m mavca.sweep --profile {spec.name} --stage train --seeds {k})"
        )
        return []
    out = results_dir(results_root, k)
    print(f"seed {k}: evaluating {policy} into {out}", flush=True)
    rows = evaluation.run_grid(["sac"], scenarios, speeds, policy=str(policy), out_dir=out, **kw)
    return [rows.assign(training_seed=k)]


def main(argv: list[str] | None = None) -> None:
    from mavca import evaluation, pipeline

    parser = argparse.ArgumentParser(
        prog="mavca.sweep", description="Train and evaluate several training seeds of a profile."
    )
    parser.add_argument("--profile", default="cpu", help=f"one of {', '.join(PROFILE_NAMES)}")
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="training seeds (default: the profile's pipeline.train.training_seeds)",
    )
    parser.add_argument(
        "--backend", default="process", help=f"one of {', '.join(evaluation.BACKENDS)}"
    )
    parser.add_argument(
        "--address", default=None, help='a Ray cluster to join ("auto" or HOST:PORT)'
    )
    parser.add_argument("--stage", default="all", help=f"one of {', '.join(STAGES)}")
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="parallel trials (and CPUs of a local Ray instance); default: the profile's",
    )
    parser.add_argument(
        "--out-root",
        default=str(ROOT),
        help="where runs/ and data/ are (relative: to the current directory)",
    )
    cli.add_debug_flag(parser)
    args = parser.parse_args(argv)
    try:
        spec = load_profile(check_profile_name(args.profile))
        evaluation.check_backend(args.backend)
        if args.stage not in STAGES:
            raise ValueError(f"unknown stage {args.stage!r}; valid: {', '.join(STAGES)}")
        seeds = args.seeds if args.seeds is not None else spec.pipeline.train["training_seeds"]
        seeds = check_training_seeds(seeds, "--seeds")
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
    except (ValueError, KeyError) as err:
        parser.error(str(err))
    where = pipeline.paths(args.profile, pipeline.resolve_out_root(args.out_root))
    how = dict(backend=args.backend, address=args.address, workers=args.workers)
    with evaluation.keep_ray():  # "ray": one instance for both stages, if either has work
        if args.stage in ("train", "all"):
            train_seeds(spec, seeds, where["runs"], where["models"], **how)
        if args.stage in ("evaluate", "all"):
            rows = evaluate_seeds(spec, seeds, where["models"], where["results"], **how)
            if len(rows):
                sr = rows.groupby(["training_seed", "v_d"]).success.mean().unstack()
                print(f"success rate per training seed and v_d:\n{sr.round(2)}")


if __name__ == "__main__":
    sys.exit(cli.run(main, sys.argv[1:], "mavca.sweep"))
