"""Statistics across training seeds: is "the policy beats APF-CATF" a property of the method,
or of one lucky run?

Each training seed K of the policy is evaluated on the Table I grid into
`data/results/<profile>/seeds/seed_<K>/` (same format as `data/results/<profile>`, method
label "sac"); APF-CATF has no training seed and its rows stay in `data/results/<profile>`.

Words used below, per speed v_d:

- a *cell* is (training seed, scenario); its score is its SR, the mean of S_n over its trials.
- rliable's score matrix has shape (num_runs, num_tasks). For the policy a run is a training
  seed, a task is a scenario, and the entry is that cell's SR (so a 3-seed grid is 3 x 10).
- APF-CATF is deterministic given the trial seeds and has no training seed: it is **one run**,
  a 1 x num_tasks matrix of its cell SRs. rliable's run-level bootstrap has nothing to
  resample in it, so its IQM interval is a point and P(policy > APF-CATF) is conditional on
  APF-CATF's evaluation as flown; APF-CATF's trial noise is in its mean-SR interval.

Statistics (rows of `across_seeds`):

- `seed_SR`: each training seed's mean SR over the scenarios; interval: trials resampled with
  replacement within each scenario.
- `mean_SR`: the across-seed mean SR (mean over scenarios of the mean over seeds); interval: a
  two-level stratified bootstrap. Per replicate and per scenario, the seeds are drawn with
  replacement (independently in each scenario, as rliable's stratified bootstrap does), then
  each drawn (seed, scenario) cell's trials are drawn with replacement. Since S_n is 0 or 1,
  drawing n trials from a cell of SR p is drawing Binomial(n, p) successes, which is what the
  code does. For APF-CATF (one run) this is the trial bootstrap of `tables.bootstrap_sr`.
- `IQM`: rliable's interquartile mean (`metrics.aggregate_iqm`) over all cells of the score
  matrix; interval: `library.get_interval_estimates` (runs resampled within each task).
- `P_improvement`: rliable's `metrics.probability_of_improvement` of the policy over
  APF-CATF: per scenario, the chance that a seed's SR beats APF-CATF's (ties count half),
  averaged over scenarios; interval: `get_interval_estimates` on the pair, policy seeds
  resampled within each scenario (APF-CATF's one run stays).

Intervals are percentile intervals; every bootstrap is seeded (`seed`). With one seed or one
trial per cell the corresponding intervals collapse to the point estimate.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from rliable import library as rly
from rliable import metrics as rlm

from mavca import evaluation, metrics
from mavca.atomic import write_atomic
from mavca.worlds import SCENARIOS

POLICY = "sac"
BASELINE = "apf"
SEEDS_DIR = "seeds"
STATISTICS = ("seed_SR", "mean_SR", "IQM", "P_improvement")
COLUMNS = (
    "v_d",
    "method",
    "statistic",
    "training_seed",
    "value",
    "lo",
    "hi",
    "n_runs",
    "n_scenarios",
    "n_trials",
    "resampled",
)
RESAMPLED = {
    "seed_SR": "trials within each scenario",
    "mean_SR": "seeds within each scenario, then trials within each (seed, scenario) cell",
    "mean_SR_one_run": "trials within each scenario (one run)",
    "IQM": "runs within each scenario (rliable)",
    "P_improvement": "policy seeds within each scenario (rliable); APF-CATF's one run fixed",
}
_SEED_FOLDER = re.compile(r"seed_(\d+)")


# --- Loading -----------------------------------------------------------------------------------
def seeds_dir(results_dir: str | Path) -> Path:
    """Where the per-seed evaluations of a profile live: <results_dir>/seeds."""
    return Path(results_dir) / SEEDS_DIR


def seed_dirs(results_dir: str | Path) -> dict[int, Path]:
    """The per-seed result folders that hold an evaluation (a manifest), by training seed."""
    root = seeds_dir(results_dir)
    found = {}
    if root.is_dir():
        for folder in root.iterdir():
            match = _SEED_FOLDER.fullmatch(folder.name)
            if match and folder.is_dir() and (folder / evaluation.MANIFEST).exists():
                found[int(match.group(1))] = folder
    return dict(sorted(found.items()))


def has_seed_results(results_dir: str | Path) -> bool:
    """True when at least one training seed has an evaluation under <results_dir>/seeds."""
    return bool(seed_dirs(results_dir))


def load_seed_results(results_dir: str | Path, seeds: Sequence[int] | None = None) -> pd.DataFrame:
    """The policy's trial rows of every training seed, with a `training_seed` column.

    `seeds` None: every seed_<K> folder with a manifest; else exactly those seeds, and a
    ValueError naming the folders that exist when one is missing or empty.
    """
    found = seed_dirs(results_dir)
    wanted = list(found) if seeds is None else [int(k) for k in seeds]
    missing = [k for k in wanted if k not in found]
    if not wanted or missing:
        what = f"seeds {missing}" if missing else "any training seed"
        raise ValueError(
            f"no evaluation for {what} under {seeds_dir(results_dir)} (seed_<K>/manifest.json); "
            f"seeds with results: {list(found) or 'none'} (evaluate each training seed first)"
        )
    tables = []
    for k in wanted:
        trials = evaluation.load_results(found[k])
        trials = trials[trials.method == POLICY]
        if trials.empty:
            raise ValueError(f"{found[k]}: no trials of method {POLICY!r}")
        tables.append(trials.assign(training_seed=k))
    return pd.concat(tables, ignore_index=True)


def load_baseline(results_dir: str | Path) -> pd.DataFrame:
    """APF-CATF's trial rows of the profile's evaluation (<results_dir>, method "apf")."""
    trials = evaluation.load_results(results_dir)
    trials = trials[trials.method == BASELINE]
    if trials.empty:
        raise ValueError(f"{results_dir}: no trials of method {BASELINE!r} (APF-CATF)")
    return trials.reset_index(drop=True)


# --- Score matrices ----------------------------------------------------------------------------
def scenarios_at(trials: pd.DataFrame, v_d: float) -> list[str]:
    """The scenarios flown at v_d, in Table I order."""
    names = set(trials.scenario[np.isclose(trials.v_d, v_d)])
    rank = {s: i for i, s in enumerate(SCENARIOS)}
    return sorted(names, key=lambda s: (rank.get(s, len(rank)), s))


def cell_matrices(
    trials: pd.DataFrame, v_d: float, scenarios: Sequence[str], run: str | None = "training_seed"
) -> tuple[np.ndarray, np.ndarray, list]:
    """(SR, trial count, run labels) of each (run, scenario) cell at v_d, as (runs, tasks).

    `run` is the column that names a run (None: every row is one run, as for APF-CATF). Every
    run of `trials` must have every scenario at v_d, else a ValueError names the missing cells.
    """
    runs = [0] if run is None else sorted(set(trials[run]))
    at = trials[np.isclose(trials.v_d, v_d)]
    at = at.assign(_run=0 if run is None else at[run], _s=metrics.success(at))
    cells = at.groupby(["_run", "scenario"])._s.agg(["mean", "size"])
    want = pd.MultiIndex.from_product([runs, list(scenarios)])
    missing = [c for c in want if c not in cells.index]
    if not runs or missing:
        label = run or "the run"
        raise ValueError(
            f"v_d = {v_d:g}: no trials for ({label}, scenario) {missing or list(scenarios)}; "
            "every run must cover the same scenarios"
        )
    cells = cells.reindex(want)
    shape = (len(runs), len(scenarios))
    sr = cells["mean"].to_numpy(float).reshape(shape)
    n = cells["size"].to_numpy(int).reshape(shape)
    return sr, n, runs


# --- Bootstrap ---------------------------------------------------------------------------------
def bootstrap_cells(
    sr: np.ndarray, n: np.ndarray, n_boot: int, rng: np.random.Generator
) -> np.ndarray:
    """Two-level bootstrap replicates of a (runs, tasks) SR matrix: (n_boot, runs, tasks).

    Per replicate and task: runs drawn with replacement, then each drawn cell's n trials drawn
    with replacement (Binomial(n, SR) successes, as S_n is 0 or 1).
    """
    sr, n = np.asarray(sr, float), np.asarray(n, int)
    runs, tasks = sr.shape
    pick = rng.integers(runs, size=(n_boot, runs, tasks))
    cols = np.arange(tasks)
    counts = n[pick, cols]
    return rng.binomial(counts, sr[pick, cols]) / counts


def percentile_interval(replicates: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The central `level` percentile interval of bootstrap replicates."""
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(replicates, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def mean_sr(
    sr: np.ndarray, n: np.ndarray, n_boot: int = 10_000, level: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """Mean SR of a (runs, tasks) matrix (rliable's aggregate_mean) and its two-level interval."""
    reps = bootstrap_cells(sr, n, int(n_boot), np.random.default_rng(seed))
    point = float(rlm.aggregate_mean(np.asarray(sr, float)))
    # aggregate_mean averages axis 0 (runs) then axis 0 (tasks): replicates go last.
    return (point, *percentile_interval(rlm.aggregate_mean(reps.transpose(1, 2, 0)), level))


@contextlib.contextmanager
def _global_numpy_seed(seed: int) -> Iterator[None]:
    """rliable 1.2 draws its bootstrap indices from numpy's global generator (its
    random_state argument does not reach them): seed it for the call, then restore it."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def iqm(
    scores: np.ndarray, reps: int = 2_000, level: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """rliable's IQM of a (runs, tasks) matrix and its stratified-bootstrap interval."""
    scores = np.asarray(scores, float)
    with _global_numpy_seed(seed):
        point, ci = rly.get_interval_estimates(
            {"x": scores},
            lambda x: np.array([rlm.aggregate_iqm(x)]),
            reps=int(reps),
            confidence_interval_size=level,
        )
    lo, hi = np.ravel(ci["x"])
    return float(point["x"][0]), float(lo), float(hi)


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int = 2_000, level: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """rliable's P(X > Y) of two (runs, tasks) matrices and its interval (runs of each resampled
    independently within each task)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X and Y must share their tasks, got shapes {x.shape} and {y.shape}")
    with _global_numpy_seed(seed):
        point, ci = rly.get_interval_estimates(
            {"xy": [x, y]},
            rlm.probability_of_improvement,
            reps=int(reps),
            confidence_interval_size=level,
        )
    lo, hi = np.ravel(ci["xy"])
    return float(point["xy"]), float(lo), float(hi)


# --- The table ---------------------------------------------------------------------------------
def across_seeds(
    policy: pd.DataFrame,
    baseline: pd.DataFrame | None = None,
    n_boot: int = 10_000,
    reps: int = 2_000,
    level: float = 0.95,
    seed: int = 0,
) -> pd.DataFrame:
    """The across-seed statistics per speed, tidy (columns `COLUMNS`; see the module docstring).

    `policy`: trial rows with a `training_seed` column (`load_seed_results`); `baseline`:
    APF-CATF's trial rows (`load_baseline`), or None to leave out its rows and P_improvement.
    `n_boot`: replicates of the two-level SR bootstrap; `reps`: rliable's replicates.
    """
    if "training_seed" not in policy.columns:
        raise ValueError("policy trials need a training_seed column (use load_seed_results)")
    rows = []

    def add(v_d, method, statistic, stats, n_runs, n, training_seed=None, resampled=None):
        rows.append(
            (
                v_d,
                method,
                statistic,
                training_seed,
                *stats,
                n_runs,
                n.shape[1],
                int(n.sum()),
                RESAMPLED[resampled or statistic],
            )  # fmt: skip
        )

    for v_d in sorted(set(policy.v_d)):
        tasks = scenarios_at(policy, v_d)
        sr, n, runs = cell_matrices(policy, v_d, tasks)
        for i, k in enumerate(runs):
            stats = mean_sr(sr[i : i + 1], n[i : i + 1], n_boot, level, seed)
            add(v_d, POLICY, "seed_SR", stats, 1, n[i : i + 1], training_seed=int(k))
        add(v_d, POLICY, "mean_SR", mean_sr(sr, n, n_boot, level, seed), len(runs), n)
        add(v_d, POLICY, "IQM", iqm(sr, reps, level, seed), len(runs), n)
        if baseline is None:
            continue
        b_sr, b_n, _ = cell_matrices(baseline, v_d, tasks, run=None)
        stats = mean_sr(b_sr, b_n, n_boot, level, seed)
        add(v_d, BASELINE, "mean_SR", stats, 1, b_n, resampled="mean_SR_one_run")
        add(v_d, BASELINE, "IQM", iqm(b_sr, reps, level, seed), 1, b_n)
        stats = probability_of_improvement(sr, b_sr, reps, level, seed)
        add(v_d, POLICY, "P_improvement", stats, len(runs), n)
    out = pd.DataFrame(rows, columns=list(COLUMNS))
    out["training_seed"] = out["training_seed"].astype("Int64")
    out.attrs["level"] = level
    return out


def wide(stats: pd.DataFrame, paper: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per speed, one column per statistic as text "value [lo, hi]" (seeds: value);
    with `paper` (tables.load_paper_table()) also the paper's mean SR of SAC and APF-CATF (over
    the paper's ten scenarios, whichever scenarios `stats` covers)."""
    table = {}
    for r in stats.itertuples():
        if r.statistic == "seed_SR":
            name = f"seed {r.training_seed} SR"
            table.setdefault(r.v_d, {})[name] = f"{r.value:.2f}"
            continue
        who = "P(policy > APF-CATF)" if r.statistic == "P_improvement" else None
        who = who or f"{'policy' if r.method == POLICY else 'APF-CATF'} {r.statistic}"
        table.setdefault(r.v_d, {})[who.replace("_", " ")] = (
            f"{r.value:.2f} [{r.lo:.2f}, {r.hi:.2f}]"
        )
    out = pd.DataFrame.from_dict(table, orient="index").rename_axis("v_d")
    if paper is not None:
        means = paper.pivot_table(index="v_d", columns="method", values="SR", aggfunc="mean")
        for method, name in ((POLICY, "paper SAC mean SR"), (BASELINE, "paper APF-CATF mean SR")):
            if method in means:
                out[name] = [f"{means[method].get(v, np.nan):.2f}" for v in out.index]
    return out


def to_markdown(stats: pd.DataFrame, paper: pd.DataFrame | None = None) -> str:
    """The `wide` table as Markdown, with a line on what each interval resamples."""
    table = wide(stats, paper)
    lines = ["| v_d | " + " | ".join(table.columns) + " |"]
    lines.append("|---|" + "---:|" * len(table.columns))
    for v_d, row in table.iterrows():
        lines.append(f"| {v_d:g} | " + " | ".join("–" if pd.isna(c) else c for c in row) + " |")
    level = f"{100 * stats.attrs.get('level', 0.95):g} %"
    seeds = sorted(stats.training_seed.dropna().unique())
    lines += [
        "",
        f"Training seeds {', '.join(map(str, seeds))}; {level} percentile bootstrap intervals. "
        "mean SR: seeds resampled within each scenario, then trials within each (seed, "
        "scenario) cell (APF-CATF, one run: trials within each scenario). IQM and P(policy > "
        "APF-CATF): rliable's stratified bootstrap over runs (a run is a training seed; "
        "APF-CATF is one run, held fixed).",
    ]
    return "\n".join(lines) + "\n"


def write_tables(
    stats: pd.DataFrame, out_dir: str | Path, paper: pd.DataFrame | None = None
) -> list[Path]:
    """Write across_seeds.csv (tidy) and across_seeds.md into `out_dir`, atomically."""
    out = Path(out_dir)
    csv, md = out / "across_seeds.csv", out / "across_seeds.md"
    write_atomic(csv, stats.to_csv(index=False, float_format="%.4f"))
    write_atomic(md, to_markdown(stats, paper))
    return [csv, md]
