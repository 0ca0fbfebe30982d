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
does so needs the usual `if __name__ == "__main__":` guard (notebooks do not).

>>> df = run_trials("apf", "PG", 3.5, n_trials=10, workers=2)
>>> metrics.summarize(df)[["SR", "S_DOD", "ACE"]]
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import multiprocessing as mp
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mavca import metrics, paper

METHODS = ("apf", "sac")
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

    @property
    def group(self) -> tuple[str, str, float]:
        return (self.label, self.scenario, self.v_d)


# --- Validation ----------------------------------------------------------------------------
def evaluation_scenarios() -> tuple[str, ...]:
    """Scenarios a trial can run in: the fixed layouts of Table I plus "empty"."""
    from mavca.worlds import SCENARIOS

    return (*SCENARIOS, "empty")


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {METHODS}")
    return method


def check_scenario(scenario: str) -> str:
    valid = evaluation_scenarios()
    if scenario not in valid:
        raise ValueError(f"unknown evaluation scenario {scenario!r}; valid: {valid}")
    return scenario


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


def load_results(out_dir: str | Path | None = None) -> pd.DataFrame:
    """Every trial row under `out_dir` (default data/results/), all CSVs concatenated."""
    files = sorted(Path(out_dir or DEFAULT_OUT_DIR).glob("*.csv"))
    if not files:
        return pd.DataFrame(columns=COLUMNS)
    return pd.concat([pd.read_csv(f) for f in files], ignore_index=True)


def load_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """A trial's trajectory arrays (p, p_r, v, u, collision_point, ...)."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _write_csv_atomic(df: pd.DataFrame, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            df.to_csv(f, index=False)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _read_done(target: Path) -> pd.DataFrame:
    if not target.exists():
        return pd.DataFrame(columns=COLUMNS)
    return pd.read_csv(target, dtype={"config": str})


# --- One trial -----------------------------------------------------------------------------
def make_env(method: str, scenario: str, v_d: float, image_size: tuple[int, int]):
    """The evaluation env: eval noise on, depth only for APF-CATF."""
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
    """An SB3 model from a path (loaded on CPU), or the model itself."""
    if isinstance(policy, str | os.PathLike):
        from stable_baselines3 import SAC

        return SAC.load(str(policy), device="cpu")
    if not hasattr(policy, "predict"):
        raise ValueError(f"policy must be a path to a saved SB3 model or a model, got {policy!r}")
    return policy


def policy_fingerprint(model) -> str:
    """A short hash of a policy's weights, so results of a retrained policy are not mixed."""
    digest = hashlib.sha256()
    for name, tensor in sorted(model.policy.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().numpy().tobytes())
    return digest.hexdigest()[:12]


def policy_image_size(model) -> tuple[int, int]:
    """(H, W) of the policy's image observation, in either channel layout."""
    from mavca.policy import image_layout

    return image_layout(model.observation_space["image"])[1]


def fly_trial(env, controller, seed: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Fly one trial to its end; returns (summary fields, trajectory arrays).

    `controller` is an `APFCATF` or an SB3 model (deterministic actions).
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


def _env_and_controller(spec: TrialSpec):
    key = (spec.method, spec.scenario, spec.v_d, spec.image_size, spec.policy_path)
    if _CACHE.get("key") != key:
        if _CACHE.get("env") is not None:
            _CACHE["env"].close()
        _CACHE.clear()
        env = make_env(spec.method, spec.scenario, spec.v_d, spec.image_size)
        if spec.method == "apf":
            from mavca.baseline import APFCATF

            controller = APFCATF()
        else:
            controller = _IN_PROCESS_MODEL or load_policy(spec.policy_path)
        _CACHE.update(key=key, env=env, controller=controller)
    return _CACHE["env"], _CACHE["controller"]


def _compact(a: np.ndarray) -> np.ndarray:
    return a.astype(np.float32) if a.dtype == np.float64 else a


def run_spec(spec: TrialSpec) -> dict[str, Any]:
    """Fly one trial, save its trajectory, return its CSV row (run in a worker or in-process)."""
    env, controller = _env_and_controller(spec)
    fields, traj = fly_trial(env, controller, spec.seed)
    target = trajectory_path(spec.out_dir, spec.label, spec.scenario, spec.v_d, spec.seed)
    # float32 halves what is committed; positions stay exact to ~10 um over 200 m.
    metrics._atomic_savez(target, **{k: _compact(v) for k, v in traj.items()})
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


def _worker_init() -> None:
    """One thread per worker: the workers are the parallelism (torch reads this on import)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"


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
) -> pd.DataFrame:
    """N noisy trials of one (method, scenario, v_d); one row per trial (see COLUMNS).

    method: "apf" (APF-CATF, depth env) or "sac" (`policy`: a saved SB3 model's path, or the
    model; its image size is used unless `image_size` is given, which must then match).
    label: the name of the method in the results (and their file names), e.g. "sac_cpu" to
    keep two policies apart; default `method`.
    Seeds already in the CSV are not flown again.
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
) -> pd.DataFrame:
    """`run_trials` over every (method, scenario, speed), sharing one pool of workers.

    `label` applies to a single method only. Longest trials are started first.
    """
    methods = [check_method(m) for m in methods]
    scenarios = [check_scenario(s) for s in scenarios]
    speeds = [check_speed(v) for v in speeds]
    if label is not None and len(methods) != 1:
        raise ValueError(f"label names one method, got methods {methods}")
    if int(n_trials) < 1 or int(workers) < 1:
        raise ValueError(f"n_trials and workers must be >= 1, got {n_trials} and {workers}")
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT_DIR
    out.mkdir(parents=True, exist_ok=True)

    model, policy_path = None, None
    if "sac" in methods:
        if policy is None:
            raise ValueError('method "sac" needs policy= (a saved SB3 model path, or the model)')
        model = load_policy(policy)
        size = policy_image_size(model)
        if image_size is not None and tuple(image_size) != size:
            raise ValueError(f"image_size {tuple(image_size)} does not match the policy's {size}")
        policy_path = str(policy) if isinstance(policy, str | os.PathLike) else None
        if policy_path is None and workers > 1:
            policy_path = str(out / ".policy_for_workers.zip")
            model.save(policy_path)
    sizes = {"apf": tuple(image_size) if image_size is not None else paper.IMAGE_SIZE}
    if model is not None:
        sizes["sac"] = size

    policy_id = {"sac": policy_fingerprint(model)} if model is not None else {}
    specs, done = _plan(
        methods, scenarios, speeds, n_trials, seed, out, label, sizes, policy_path, policy_id
    )
    global _IN_PROCESS_MODEL
    _IN_PROCESS_MODEL = model if workers == 1 else None
    try:
        _execute(specs, done, out, workers, progress)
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


def _plan(methods, scenarios, speeds, n_trials, seed, out, label, sizes, policy_path, policy_id):
    """The trials still to fly (longest first) and what is already on disk per group.

    A row on disk counts as flown only if its `config` fingerprint (world geometry, image
    size, policy weights) matches the current one; stale rows are dropped and flown again.
    """
    from mavca.worlds import make_world

    specs, done, x_max = [], {}, {}
    for scenario in scenarios:
        world = make_world(scenario)
        x_max[scenario] = world.x_max
        d_opt = metrics.d_opt(world, scenario)
        for method, v_d in itertools.product(methods, speeds):
            name = label or method
            parts = [method, metrics.world_hash(world), sizes[method], policy_id.get(method)]
            config = hashlib.sha256(repr(parts).encode()).hexdigest()[:12]
            table = _read_done(results_path(out, name, scenario, v_d))
            stale = table.config.astype(str) != config
            if stale.any():
                warnings.warn(
                    f"{results_path(out, name, scenario, v_d)}: {int(stale.sum())} trials were "
                    "flown with another world, image size or policy; flying them again",
                    stacklevel=3,
                )
                table = table[~stale].reset_index(drop=True)
            done[(name, scenario, v_d)] = table
            flown = set(table.seed.astype(int))
            path = policy_path if method == "sac" else None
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
                        )
                    )
    specs.sort(key=lambda s: -paper.i_max_for(x_max[s.scenario], s.v_d))
    return specs, done


def _execute(specs: list[TrialSpec], done: dict, out: Path, workers: int, progress: bool) -> None:
    """Fly `specs`, appending each finished row to its group's CSV (atomic rewrite)."""
    from tqdm.auto import tqdm

    bar = tqdm(total=len(specs), disable=not progress, desc="trials", unit="trial")

    def record(spec: TrialSpec, row: dict) -> None:
        new = pd.DataFrame([row])
        old = done[spec.group]
        table = pd.concat([old, new], ignore_index=True) if len(old) else new
        table = table.sort_values("seed").reset_index(drop=True)
        done[spec.group] = table
        _write_csv_atomic(table, results_path(out, *spec.group))
        bar.update(1)

    try:
        if workers == 1 or len(specs) <= 1:
            with _one_torch_thread():
                for spec in specs:
                    record(spec, run_spec(spec))
            return
        methods = mp.get_all_start_methods()
        context = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init) as pool:
            pending = {pool.submit(run_spec, spec): spec for spec in specs}
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    record(pending.pop(future), future.result())
    finally:
        bar.close()


def summarize_results(out_dir: str | Path | None = None) -> pd.DataFrame:
    """`metrics.summarize` over every trial on disk."""
    return metrics.summarize(load_results(out_dir))
