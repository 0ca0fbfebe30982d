"""Evaluation trials (Sec. IV-C): N_tr noisy trials per (method, scenario, v_d), resumable.

Trial k of a run with base seed s flies `env.reset(seed=s + k)` with `eval_noise=True`, so the
start offset y_n and the jerk noise are fixed by the seed. Each trial leaves

- one row of the results CSV `<out_dir>/<label>_<scenario>_v<v_d>.csv` (rewritten atomically
  after every trial, so an interrupted run loses at most the trials in flight), and
- its trajectory `<out_dir>/trajectories/<label>_<scenario>_v<v_d>/seed<seed>.npz`: per step the
  position p, reference p_r, velocity v, commanded jerk u (before noise), and the collision
  point (NaN if none); APF runs add dist_min and whether the AVCFFF branch was active.

A rerun skips the seeds already in the CSV. Trials run in worker processes (spawn/forkserver,
each with its own env and hence its own pybullet client) when `workers > 1`; a script that
does so needs the usual `if __name__ == "__main__":` guard (notebooks do not). With
`backend="ray"` each trial is a Ray task instead (a local instance of `workers` CPUs, or the
cluster at `ray_address`); rows are merged the same way, so the results are the same rows.

>>> df = run_trials("apf", "PG", 3.5, n_trials=10, workers=2)
>>> metrics.summarize(df)[["SR", "S_DOD", "ACE"]]
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import itertools
import json
import multiprocessing as mp
import os
import sys
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mavca import metrics, paper, stopping
from mavca.atomic import atomic_open, atomic_path, savez_atomic, write_atomic

METHODS = ("apf", "sac", "apf_est")  # APF-CATF on true depth; the policy; APF-CATF on its encoder
POLICY_METHODS = ("sac", "apf_est")  # need a saved policy: its actor, or its frozen encoder
BACKENDS = ("process", "ray")  # how trials run: worker processes here, or Ray tasks
DEFAULT_OUT_DIR = Path(__file__).resolve().parents[1] / "data" / "results"
COLUMNS = (
    "method",
    "scenario",
    "v_d",
    "trial",
    "seed",
    "success",
    "collision",
    "deviation_exceeded",
    "truncated",
    "steps",
    "mean_displacement",
    "d_opt",
    "ace",
    "ace_eq13",
    "y0",
    "x_final",
    "wall_s",
    "config",
)


@dataclass(frozen=True)
class TrialSpec:
    """Everything a worker needs to fly one trial (picklable)."""

    method: str
    label: str
    scenario: str
    v_d: float
    trial: int
    seed: int
    image_size: tuple[int, int]
    policy_path: str | None
    out_dir: str
    d_opt: float
    config: str
    save_trajectory: bool = True

    @property
    def group(self) -> tuple[str, str, float]:
        return (self.label, self.scenario, self.v_d)


# --- Validation ----------------------------------------------------------------------------
def evaluation_scenarios() -> tuple[str, ...]:
    """Scenarios a trial can run in: the fixed layouts of Table I, the hard suite and "empty"."""
    from mavca.worlds.scenarios import HARD_SUITE, SCENARIOS

    return (*SCENARIOS, *HARD_SUITE, "empty")


def check_method(method: str) -> str:
    """A method of `METHODS`, or ValueError naming them."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {METHODS}")
    return method


def check_scenario(scenario: str) -> str:
    """A scenario a trial can fly (`evaluation_scenarios`), or ValueError naming them; "train"
    is not one (mavca.worlds.check_world_scenario accepts it)."""
    valid = evaluation_scenarios()
    if scenario not in valid:
        raise ValueError(f"unknown evaluation scenario {scenario!r}; valid: {valid}")
    return scenario


def check_backend(backend: str) -> str:
    """ "process" (multiprocessing, needs no Ray) or "ray", or ValueError naming them."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    return backend


def check_speed(v_d: float) -> float:
    """A requested speed, as the env accepts it (finite, positive), or ValueError."""
    from mavca.envs import check_speed as env_check_speed

    return env_check_speed(v_d)


# --- Files ---------------------------------------------------------------------------------
def _stem(label: str, scenario: str, v_d: float) -> str:
    return f"{label}_{scenario}_v{v_d:g}"


def results_path(out_dir: str | Path, label: str, scenario: str, v_d: float) -> Path:
    """The CSV of one (method label, scenario, v_d)."""
    return Path(out_dir) / f"{_stem(label, scenario, v_d)}.csv"


def trajectory_path(out_dir: str | Path, label: str, scenario: str, v_d: float, seed: int) -> Path:
    """The npz trajectory of one trial."""
    return Path(out_dir) / "trajectories" / _stem(label, scenario, v_d) / f"seed{seed}.npz"


# Explicit column types of a results CSV: the loader parses every cell against them.
BOOL_COLUMNS = ("collision", "deviation_exceeded", "truncated")
INT_COLUMNS = ("trial", "seed", "success", "steps")
STR_COLUMNS = ("method", "scenario", "config")
DTYPES = {
    c: "bool"
    if c in BOOL_COLUMNS
    else "int64"
    if c in INT_COLUMNS
    else "str"
    if c in STR_COLUMNS
    else "float64"
    for c in COLUMNS
}
MANIFEST = "manifest.json"
LOCK = ".results.lock"


def _parse_cell(column: str, text: str) -> None:
    """Raise ValueError unless `text` is a valid value of `column` as run_trials writes it."""
    if column in BOOL_COLUMNS:
        if text not in ("True", "False"):
            raise ValueError(f"{column}={text!r} is not True or False")
    elif column in INT_COLUMNS:
        if not text.lstrip("-").isdigit():
            raise ValueError(f"{column}={text!r} is not an integer")
    elif column in STR_COLUMNS:
        if not text:
            raise ValueError(f"{column} is empty")
    else:
        try:
            float(text)
        except ValueError:
            raise ValueError(f"{column}={text!r} is not a number") from None


def _check_row(fields: list[str], cell: tuple[str, str, float] | None) -> None:
    if len(fields) != len(COLUMNS):
        raise ValueError(f"{len(fields)} fields, expected {len(COLUMNS)}")
    row = dict(zip(COLUMNS, fields, strict=True))
    for column, text in row.items():
        _parse_cell(column, text)
    if int(row["success"]) != metrics.success(
        {k: row[k] == "True" for k in ("collision", "deviation_exceeded")}
    ):
        raise ValueError(f"success={row['success']} contradicts collision / deviation_exceeded")
    if int(row["seed"]) < 0:
        raise ValueError(f"seed={row['seed']} is negative")
    if cell is not None and (row["method"], row["scenario"], float(row["v_d"])) != cell:
        raise ValueError(
            f"row of {row['method']} {row['scenario']} {row['v_d']} in another cell's file"
        )


def read_results(
    path: str | Path, cell: tuple[str, str, float] | None = None, round_trip: bool = False
) -> tuple[pd.DataFrame, list[str]]:
    """The valid rows of one results CSV, typed, and one problem line ("file:line: why") per
    row that does not parse. A missing file has no rows; an unreadable header loses them all.

    `cell` (label, scenario, v_d): also reject rows that belong to another cell.
    `round_trip`: parse floats exactly (pandas' default parser can miss by one unit in the
    last place), so that writing the rows back gives the same text.
    """
    import csv
    import io

    path = Path(path)
    if not path.exists():
        return pd.DataFrame({c: pd.Series(dtype=t) for c, t in DTYPES.items()}), []
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("utf-8", errors="replace")  # the damaged rows fail below, by line
    lines = text.splitlines()
    problems, good = [], []
    header = next(csv.reader(lines[:1]), [])
    if tuple(header) != COLUMNS:
        problems.append(f"{path}:1: not a results header (expected {','.join(COLUMNS)})")
        lines = [",".join(COLUMNS)]
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = next(csv.reader([line]))
        try:
            if "\ufffd" in line:
                raise ValueError("bytes that are not UTF-8 text")
            _check_row(fields, cell)
        except ValueError as err:
            problems.append(f"{path}:{number}: {err}")
            continue
        good.append(line)
    # pandas parses the validated text, so values are exactly what pd.read_csv always gave.
    precision = "round_trip" if round_trip else None
    text = "\n".join([",".join(COLUMNS), *good])
    table = pd.read_csv(io.StringIO(text), dtype=DTYPES, float_precision=precision)
    return table, problems


def read_manifest(out_dir: str | Path) -> list[dict]:
    """The cells of the current evaluation in `out_dir`: method label, scenario, v_d, config
    fingerprint and trial seeds, as `run_grid` last recorded them ([] when none); a cell flown
    without trajectory files says `"trajectories": false`."""
    path = Path(out_dir) / MANIFEST
    if not path.exists():
        return []
    try:
        cells = json.loads(path.read_text())["cells"]
        for c in cells:
            c["v_d"] = float(c["v_d"])
            c["seeds"] = [int(k) for k in c["seeds"]]
            str(c["method"]), str(c["scenario"]), str(c["config"])
            if not isinstance(c.get("trajectories", True), bool):
                raise TypeError(f"trajectories={c['trajectories']!r} is not true or false")
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(
            f"{path}: not a results manifest ({err}); run the evaluation again"
        ) from None
    return cells


def _update_manifest(out: Path, cells: list[dict]) -> None:
    """Record `cells` as the current evaluation of their method labels (call under the lock).

    Every earlier cell of those labels is dropped: the manifest describes the last grid each
    label was evaluated on, so a table never mixes a new run with the rest of an old one.
    """
    labels = {c["method"] for c in cells}
    kept = [c for c in read_manifest(out) if c["method"] not in labels]
    every = sorted(kept + cells, key=lambda c: (c["method"], c["scenario"], c["v_d"]))
    lines = ",\n".join(" " + json.dumps(c) for c in every)
    write_atomic(out / MANIFEST, '{"cells": [\n' + lines + "\n]}\n")


def load_results(out_dir: str | Path | None = None) -> pd.DataFrame:
    """The trial rows of the current evaluation under `out_dir` (default data/results/).

    Exactly the rows the manifest names: per cell (method, scenario, v_d) the rows of its CSV
    with the cell's config fingerprint and trial seeds. A row that does not parse is reported
    by file and line; a cell with a missing or duplicated trial is a ValueError (run the
    evaluation again: it flies what is missing); other CSVs in the folder are ignored with a
    warning.
    """
    out = Path(out_dir or DEFAULT_OUT_DIR)
    cells = read_manifest(out)
    if not cells:
        raise ValueError(f"no results manifest {out / MANIFEST}: run the evaluation (02_evaluate)")
    wanted = {results_path(out, c["method"], c["scenario"], c["v_d"]) for c in cells}
    stray = sorted(p.name for p in out.glob("*.csv") if p not in wanted)
    if stray:
        warnings.warn(f"{out}: ignoring files not in the current evaluation: {stray}", stacklevel=2)
    tables, problems = [], []
    for c in cells:
        path = results_path(out, c["method"], c["scenario"], c["v_d"])
        table, bad = read_results(path, (c["method"], c["scenario"], c["v_d"]))
        for line in bad:
            warnings.warn(line, stacklevel=2)
        table = table[(table.config == c["config"]) & table.seed.isin(c["seeds"])]
        duplicated = sorted(set(table.seed[table.seed.duplicated()]))
        missing = sorted(set(c["seeds"]) - set(table.seed))
        if duplicated:
            problems.append(f"{path}: seeds {duplicated} appear more than once")
        if missing:
            problems.append(f"{path}: no valid row for seeds {missing}")
        tables.append(table)
    if problems:
        raise ValueError(
            "; ".join(problems) + " (run the evaluation again: it flies the missing trials)"
        )
    return pd.concat(tables, ignore_index=True)


def result_files(out_dir: str | Path) -> list[Path]:
    """Every file of the current evaluation: the manifest, its CSVs and trajectories (of the
    cells flown with them)."""
    out = Path(out_dir)
    files = [out / MANIFEST]
    for c in read_manifest(out):
        files.append(results_path(out, c["method"], c["scenario"], c["v_d"]))
        if c.get("trajectories", True):
            files += [
                trajectory_path(out, c["method"], c["scenario"], c["v_d"], k) for k in c["seeds"]
            ]
    return files


def load_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """A trial's trajectory arrays (p, p_r, v, u, collision_point, ...)."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _write_csv_atomic(df: pd.DataFrame, target: Path) -> None:
    with atomic_open(target, "w", newline="") as f:
        df.to_csv(f, index=False)


def _results_lock(out: Path):
    """One writer at a time per results folder (held only while a CSV is merged)."""
    from filelock import FileLock

    return FileLock(out / LOCK)


# --- One trial -----------------------------------------------------------------------------
def make_env(method: str, scenario: str, v_d: float, image_size: tuple[int, int]):
    """The evaluation env: eval noise on, depth only for APF-CATF on true depth ("apf")."""
    import gymnasium as gym

    import mavca  # noqa: F401  (registers the env)

    return gym.make(
        "mavca/Teleop-v0",
        scenario=scenario,
        v_d=v_d,
        image_size=tuple(image_size),
        with_depth=method == "apf",
        eval_noise=True,
    )


def load_policy(policy: Any):
    """An SB3 model from a path (loaded on CPU; as SB3, "x" may mean "x.zip"), or the model
    itself. A missing file is a FileNotFoundError naming the path as given (SB3 names it with
    ".zip" appended)."""
    if isinstance(policy, str | os.PathLike):
        from stable_baselines3 import SAC

        if not Path(policy).is_file() and not Path(f"{policy}.zip").is_file():
            raise FileNotFoundError(errno.ENOENT, "no saved policy", str(policy))
        return SAC.load(str(policy), device="cpu")
    if not hasattr(policy, "predict"):
        raise ValueError(f"policy must be a path to a saved SB3 model or a model, got {policy!r}")
    return policy


def policy_fingerprint(model) -> str:
    """A short hash of a policy's weights, so results of a retrained policy are not mixed."""
    return weights_fingerprint(model.policy)


def weights_fingerprint(module) -> str:  # noqa: ANN001 (a torch module)
    """A short hash of a torch module's weights (its state dict, names and values)."""
    digest = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().numpy().tobytes())
    return digest.hexdigest()[:12]


def policy_image_size(model) -> tuple[int, int]:
    """(H, W) of the policy's image observation, in either channel layout."""
    from mavca.policy import image_layout

    return image_layout(model.observation_space["image"])[1]


def fly_trial(env, controller, seed: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Fly one trial to its end; returns (summary fields, trajectory arrays).

    `controller` is an `APFCATF` (or anything with its `act`, `reset` and `last`, such as
    `apf_est.EstimatedDepthAPF`) or an SB3 model (deterministic actions).
    """
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    is_apf = hasattr(controller, "act")
    if is_apf:
        controller.reset()
    p, p_r, v, u, dist_min, avcfff = [info["position"]], [info["reference"]], [], [], [], []
    v.append(info["velocity"])
    terminated = truncated = False
    while not (terminated or truncated):
        if is_apf:
            action = controller.act(obs, info)
            dist_min.append(controller.last["dist_min"])
            avcfff.append(controller.last["mode"] == "avcfff")
        else:
            action, _ = controller.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        p.append(info["position"])
        p_r.append(info["reference"])
        v.append(info["velocity"])
        u.append(info["jerk"])
    hit = info.get("collision_point")
    traj = {
        "p": np.array(p),
        "p_r": np.array(p_r),
        "v": np.array(v),
        "u": np.array(u),
        "collision_point": np.full(3, np.nan) if hit is None else np.asarray(hit, float),
    }
    if is_apf:
        traj["dist_min"] = np.array(dist_min)
        traj["avcfff"] = np.array(avcfff)
    fields = {
        "collision": bool(info["collision"]),
        "deviation_exceeded": bool(info["deviation_exceeded"]),
        "truncated": bool(truncated),
        "steps": int(info["step"]),
        "mean_displacement": metrics.mean_displacement(traj["p"], traj["p_r"]),
        "ace": metrics.ace(traj["u"], paper.DT),
        "ace_eq13": metrics.ace_eq13(traj["u"], paper.DT),
        "y0": float(p[0][1]),
        "x_final": float(p[-1][0]),
        "wall_s": time.perf_counter() - t0,
    }
    fields["success"] = metrics.success(fields)
    return fields, traj


# A worker keeps its env and controller between trials of the same configuration; a model
# passed in memory is used directly when trials run in this process.
_CACHE: dict[str, Any] = {}
_IN_PROCESS_MODEL: Any = None


def _drop_cache() -> None:
    env = _CACHE.get("env")
    _CACHE.clear()
    if env is not None:
        with contextlib.suppress(Exception):
            env.close()


def _env_and_controller(spec: TrialSpec):
    key = (spec.method, spec.scenario, spec.v_d, spec.image_size, spec.policy_path)
    if _CACHE.get("key") != key:
        _drop_cache()
        env = make_env(spec.method, spec.scenario, spec.v_d, spec.image_size)
        if spec.method == "apf":
            from mavca.baseline import APFCATF

            controller = APFCATF()
        else:
            controller = _IN_PROCESS_MODEL or load_policy(spec.policy_path)
        if spec.method == "apf_est":
            from mavca.apf_est import EstimatedDepthAPF

            controller = EstimatedDepthAPF.from_policy(controller)
        _CACHE.update(key=key, env=env, controller=controller)
    return _CACHE["env"], _CACHE["controller"]


def _compact(a: np.ndarray) -> np.ndarray:
    return a.astype(np.float32) if a.dtype == np.float64 else a


def run_spec(spec: TrialSpec) -> dict[str, Any]:
    """Fly one trial, save its trajectory (unless the spec says not to), return its CSV row
    (run in a worker process, a Ray task or in-process)."""
    env, controller = _env_and_controller(spec)
    try:
        fields, traj = fly_trial(env, controller, spec.seed)
    except BaseException:
        _drop_cache()  # a half-flown env is never reused by the next trial
        raise
    if spec.save_trajectory:
        target = trajectory_path(spec.out_dir, spec.label, spec.scenario, spec.v_d, spec.seed)
        # float32 halves what is committed; positions stay exact to ~10 um over 200 m.
        savez_atomic(target, **{k: _compact(v) for k, v in traj.items()})
    row = dict(method=spec.label, scenario=spec.scenario, v_d=spec.v_d, trial=spec.trial)
    row.update(seed=spec.seed, d_opt=spec.d_opt, config=spec.config, **fields)
    return {k: row[k] for k in COLUMNS}


@contextlib.contextmanager
def _one_torch_thread():
    """Batch-1 inference is fastest on one thread; on a busy machine more threads spin (measured
    2.4 ms vs 127 ms per SB3 predict at 36x64 with two contended cores). Restored afterwards."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _worker_init(driver: int | None = None) -> None:
    """One thread per worker: the workers are the parallelism. torch reads the variables on
    import; a worker whose torch is already imported (the forkserver preloads `__main__`, and
    `python -m mavca.sweep`'s main imports torch) is set directly: with two threads per worker
    on two cores a trial ran 5-10 times slower. The worker ends with `driver`, the process
    that runs the pool, however it ends (`stopping.die_with_parent`)."""
    stopping.die_with_parent(driver)
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


# --- Runs ----------------------------------------------------------------------------------
def run_trials(
    method: str,
    scenario: str,
    v_d: float,
    n_trials: int = paper.N_TRIALS,
    seed: int = 0,
    policy: Any = None,
    workers: int = 1,
    out_dir: str | Path | None = None,
    image_size: tuple[int, int] | None = None,
    progress: bool = True,
    label: str | None = None,
    save_trajectories: bool = True,
    backend: str = "process",
    ray_address: str | None = None,
) -> pd.DataFrame:
    """N noisy trials of one (method, scenario, v_d); one row per trial (see COLUMNS).

    method: "apf" (APF-CATF, depth env), "sac" (`policy`: a saved SB3 model's path, or the
    model; its image size is used unless `image_size` is given, which must then match) or
    "apf_est" (APF-CATF on the depth `policy`'s frozen encoder estimates from the RGB frame,
    at the policy's image size: `mavca.apf_est`).
    label: the name of the method in the results (and their file names), e.g. "sac_cpu" to
    keep two policies apart; default `method`.
    Seeds already in the CSV are not flown again. See `run_grid` for the last three.
    """
    return run_grid(
        [method],
        [scenario],
        [v_d],
        n_trials,
        seed,
        policy,
        workers,
        out_dir,
        image_size,
        progress,
        label,
        save_trajectories,
        backend,
        ray_address,
    )


def run_grid(
    methods: Sequence[str],
    scenarios: Sequence[str],
    speeds: Sequence[float],
    n_trials: int = paper.N_TRIALS,
    seed: int = 0,
    policy: Any = None,
    workers: int = 1,
    out_dir: str | Path | None = None,
    image_size: tuple[int, int] | None = None,
    progress: bool = True,
    label: str | None = None,
    save_trajectories: bool = True,
    backend: str = "process",
    ray_address: str | None = None,
) -> pd.DataFrame:
    """`run_trials` over every (method, scenario, speed), sharing one pool of workers.

    `label` applies to a single method only. Longest trials are started first.
    save_trajectories: False writes no trajectory files (a row then counts as flown without
    one); the manifest records it.
    backend: "process" (worker processes; Ray is not imported) or "ray" (each trial a Ray
    task of one CPU: a local instance of `workers` CPUs unless one is running in this process,
    or the cluster at `ray_address`, whose nodes must see this repository and `out_dir` at the
    same paths). The results are the same rows either way (only `wall_s` differs).
    """
    check_backend(backend)
    methods = [check_method(m) for m in methods]
    scenarios = [check_scenario(s) for s in scenarios]
    speeds = [check_speed(v) for v in speeds]
    if label is not None and len(methods) != 1:
        raise ValueError(f"label names one method, got methods {methods}")
    for name, value, low in (("n_trials", n_trials, 1), ("workers", workers, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT_DIR
    out.mkdir(parents=True, exist_ok=True)

    model, policy_path = None, None
    needs_policy = [m for m in methods if m in POLICY_METHODS]
    if needs_policy:
        if policy is None:
            raise ValueError(
                f"method {needs_policy[0]!r} needs policy= (a saved SB3 model path, or the model)"
            )
        model = load_policy(policy)
        size = policy_image_size(model)
        if image_size is not None and tuple(image_size) != size:
            raise ValueError(f"image_size {tuple(image_size)} does not match the policy's {size}")
        policy_path = str(policy) if isinstance(policy, str | os.PathLike) else None
        if "apf_est" in methods:
            from mavca.policy import policy_encoder

            policy_encoder(model)  # an end-to-end image policy fails here, not in a worker
    sizes = {"apf": tuple(image_size) if image_size is not None else paper.IMAGE_SIZE}
    policy_id = {}
    if model is not None:
        # apf_est's rows depend on the encoder: its config carries the policy's digest too
        digest = policy_fingerprint(model)
        sizes.update(sac=size, apf_est=size)
        policy_id.update(sac=digest, apf_est=digest)
    if model is not None and policy_path is None and (workers > 1 or backend == "ray"):
        # named by the weights: two runs at once write the same file, atomically
        policy_path = str(out / f".policy_for_workers_{policy_id['sac']}.zip")
        with atomic_path(policy_path) as tmp:
            model.save(tmp)
    specs, done, configs = _plan(
        methods, scenarios, speeds, n_trials, seed, out, label, sizes, policy_path, policy_id,
        save_trajectories,
    )  # fmt: skip
    cells = [
        dict(
            method=m,
            scenario=sc,
            v_d=v,
            config=config,
            seeds=list(range(int(seed), int(seed) + int(n_trials))),
        )
        for (m, sc, v), config in configs.items()
    ]
    if not save_trajectories:
        for cell in cells:
            cell["trajectories"] = False
    with _results_lock(out):
        _update_manifest(out, cells)
    global _IN_PROCESS_MODEL
    _IN_PROCESS_MODEL = model if workers == 1 and backend == "process" else None
    try:
        _execute(specs, done, out, workers, progress, backend, ray_address)
    finally:
        _IN_PROCESS_MODEL = None
    names = [label] if label is not None else methods
    wanted = [(m, s, v) for m in names for s in scenarios for v in speeds]
    seeds = set(range(seed, seed + int(n_trials)))
    tables = [done[key] for key in wanted if len(done[key])]
    if not tables:
        return pd.DataFrame(columns=COLUMNS)
    result = pd.concat(tables, ignore_index=True)
    result = result[result.seed.isin(seeds)].copy()
    result["trial"] = result.seed - seed  # rows from an earlier run may have had another base
    return result.sort_values(["method", "scenario", "v_d", "trial"]).reset_index(drop=True)


def _plan(
    methods, scenarios, speeds, n_trials, seed, out, label, sizes, policy_path, policy_id,
    save_trajectories=True,
):  # fmt: skip
    """The trials still to fly (longest first), what is already on disk per group, and each
    group's config fingerprint.

    A row on disk counts as flown only if it parses, its `config` fingerprint (world geometry,
    image size, policy weights) matches the current one and its trajectory file exists (when
    trajectories are saved); any other row is reported and flown again.
    """
    from mavca.worlds import make_world

    specs, done, configs, x_max = [], {}, {}, {}
    for scenario in scenarios:
        world = make_world(scenario)
        x_max[scenario] = world.x_max
        d_opt = metrics.d_opt(world, scenario)
        for method, v_d in itertools.product(methods, speeds):
            name = label or method
            parts = [method, metrics.world_hash(world), sizes[method], policy_id.get(method)]
            config = hashlib.sha256(repr(parts).encode()).hexdigest()[:12]
            configs[(name, scenario, v_d)] = config
            table = _flown(out, (name, scenario, v_d), config, save_trajectories)
            done[(name, scenario, v_d)] = table
            flown = set(table.seed.astype(int))
            path = policy_path if method in POLICY_METHODS else None
            for k in range(int(n_trials)):
                if seed + k not in flown:
                    specs.append(
                        TrialSpec(
                            method=method,
                            label=name,
                            scenario=scenario,
                            v_d=v_d,
                            trial=k,
                            seed=seed + k,
                            image_size=sizes[method],
                            policy_path=path,
                            out_dir=str(out),
                            d_opt=d_opt,
                            config=config,
                            save_trajectory=save_trajectories,
                        )
                    )
    specs.sort(key=lambda s: -paper.i_max_for(x_max[s.scenario], s.v_d))
    return specs, done, configs


def _flown(
    out: Path, group: tuple[str, str, float], config: str, trajectories: bool = True
) -> pd.DataFrame:
    """The rows of a group that need not be flown again, with a warning for every other one."""
    path = results_path(out, *group)
    table, problems = read_results(path, group)
    for line in problems:
        warnings.warn(f"{line}; flying that trial again", stacklevel=4)
    stale = table.config != config
    if stale.any():
        warnings.warn(
            f"{path}: {int(stale.sum())} trials were flown with another world, image size or "
            "policy; flying them again",
            stacklevel=4,
        )
    table = table[~stale].drop_duplicates("seed", keep="last")
    lost = [k for k in table.seed if trajectories and not trajectory_path(out, *group, k).exists()]
    if lost:
        warnings.warn(
            f"{path}: trajectories of seeds {lost} are missing; flying them again", stacklevel=4
        )
    return table[~table.seed.isin(lost)].reset_index(drop=True)


def _execute(
    specs: list[TrialSpec],
    done: dict,
    out: Path,
    workers: int,
    progress: bool,
    backend: str = "process",
    ray_address: str | None = None,
) -> None:
    """Fly `specs`, merging each finished row into its group's CSV.

    The merge re-reads the CSV under the folder's lock, so two runs that fly trials of one
    cell at once both keep every row (each writes the file whole, atomically).
    """
    from tqdm.auto import tqdm

    bar = tqdm(total=len(specs), disable=not progress, desc="trials", unit="trial")

    def record(spec: TrialSpec, row: dict) -> None:
        target = results_path(out, *spec.group)
        with _results_lock(out):
            # exact parse: a row's text does not change when later rows are merged, so a
            # file's bytes do not depend on the order its trials finished in
            table, _ = read_results(target, spec.group, round_trip=True)
            keep = (table.config == spec.config) & (table.seed != spec.seed)
            table = pd.concat([table[keep], pd.DataFrame([row])], ignore_index=True)
            table = table.sort_values("seed").reset_index(drop=True)
            _write_csv_atomic(table, target)
        done[spec.group] = table
        bar.update(1)

    # SIGTERM stops a run like Ctrl-C: rows recorded stay, the rest is flown next time
    with stopping.stop_on_sigterm(), contextlib.closing(bar):
        if backend == "ray":
            if specs:
                _execute_ray(specs, record, workers, ray_address)
            return
        if workers == 1 or len(specs) <= 1:
            with _one_torch_thread():
                for spec in specs:
                    record(spec, run_spec(spec))
            return
        _execute_pool(specs, record, workers)


def _execute_pool(specs: list[TrialSpec], record, workers: int) -> None:
    """Fly `specs` on `workers` processes. On an error, Ctrl-C or SIGTERM what has not started
    is cancelled and the workers are killed at once (a running trial is flown next time); a
    worker whose driver was killed outright ends by itself (`_worker_init`)."""
    methods = mp.get_all_start_methods()
    context = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
    pool = ProcessPoolExecutor(
        workers, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
    )
    try:
        pending = {pool.submit(run_spec, spec): spec for spec in specs}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                record(pending.pop(future), future.result())
    except BaseException:
        stopping.end_pool(pool)
        raise
    pool.shutdown()


def _execute_ray(specs: list[TrialSpec], record, workers: int, address: str | None) -> None:
    """Each spec as a Ray task of one CPU; rows are recorded here, in the driver, as they end.

    Paths are made absolute first: a Ray worker does not run in this process's directory.
    """
    import dataclasses

    def absolute(path: str | None) -> str | None:
        return None if path is None else str(Path(path).resolve())

    with ray_session(address, workers) as ray:
        task = ray.remote(num_cpus=1)(run_spec)
        pending = {}
        for spec in specs:
            remote = dataclasses.replace(
                spec, out_dir=absolute(spec.out_dir), policy_path=absolute(spec.policy_path)
            )
            pending[task.remote(remote)] = spec
        try:
            while pending:
                finished, _ = ray.wait(list(pending), num_returns=1)
                for ref in finished:
                    record(pending.pop(ref), ray.get(ref))
        finally:
            for ref in pending:  # an error or Ctrl-C: what was not recorded is flown next time
                ray.cancel(ref, force=True)


_RAY_KEPT = {"depth": 0, "started": False}  # see keep_ray


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None):
    """Ray for the length of a block, yielding the `ray` module.

    An instance this process already joined is used as it is and left running. Otherwise
    `address=None` starts a local instance of `num_cpus` CPUs (None: all of them) and
    `address="auto"` or "HOST:PORT" joins a running cluster (`ray start --head` on its
    head node); either is shut down (left, for a cluster) when the block ends, or when the
    enclosing `keep_ray` block ends.
    """
    import logging

    import ray

    if ray.is_initialized():
        yield ray
        return
    ray.init(
        address=address,
        num_cpus=None if address else num_cpus,
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
    )
    if _RAY_KEPT["depth"]:
        _RAY_KEPT["started"] = True
        yield ray
        return
    try:
        yield ray
    finally:
        ray.shutdown()


@contextlib.contextmanager
def keep_ray():
    """Within this block the first `ray_session` that starts Ray (only when one has tasks to
    run) leaves it up for the next ones, with its warm workers; it is shut down at the end.
    Several `run_grid(backend="ray")` calls then pay Ray's start-up once, or never."""
    _RAY_KEPT["depth"] += 1
    try:
        yield
    finally:
        _RAY_KEPT["depth"] -= 1
        if not _RAY_KEPT["depth"] and _RAY_KEPT["started"]:
            _RAY_KEPT["started"] = False
            import ray

            ray.shutdown()


def summarize_results(out_dir: str | Path | None = None) -> pd.DataFrame:
    """`metrics.summarize` over every trial on disk."""
    return metrics.summarize(load_results(out_dir))


if __name__ == "__main__":
    from mavca.evaluate_cli import run

    sys.exit(run())
