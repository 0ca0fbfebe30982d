"""The reproduction pipeline: five papermill-executed notebooks, one profile, skipped when fresh.

    python -m mavca.pipeline [--profile smoke|cpu|paper] [--retrain] [--only STAGE]
                             [--backend process|ray] [--address ADDR]

Each stage is a notebook in notebooks/ executed with the parameters of the profile's `pipeline`
section (mavca/profiles/<profile>.yaml). A stage is skipped only when it is current: its stamp
parses, its key matches (the hash of the notebook, its parameters, the library's sources and the
stamps of the stages it reads), and every output it declares (`stage_outputs`) exists with the
hash the stamp recorded. Anything else re-runs it, with a one-line reason. The executed notebook
(its parameters in its metadata, as papermill records them) is stored under
notebooks/executed/<profile>/; a failed one is kept beside it as <stage>.failed.ipynb. Outputs
go to data/*/<profile>/ and figures/<profile>/. Before any stage runs, `preflight` checks that
the outputs can be written and that the policy the evaluation needs is there.

One run at a time per out-root: the pipeline holds `.mavca.lock` there while it runs, and
`.mavca.lock.json` says who holds it (PID, profile, stage). A second run waits for it, saying
once whom it waits for, or with `--no-wait` stops at once with that line. The lock is the
kernel's (flock), so a run that died, even by SIGKILL, holds nothing. SIGTERM stops a run like
Ctrl-C; the stage's kernel and everything it started (worker pools) are killed with it.

`--backend ray` runs the training seeds (01) and the evaluation trials (02) as Ray tasks
(mavca.sweep), on a local instance or the cluster at `--address`. The results are the same
rows as with the default "process", so the backend is not part of a stage's key.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import nbformat

from mavca import cli, stopping
from mavca.atomic import atomic_path, write_atomic
from mavca.profiles import PROFILE_NAMES, check_profile_name, load_profile

ROOT = Path(__file__).resolve().parent.parent
STAGES = ("00_environments", "01_train", "02_evaluate", "03_tables", "04_figures")
DEPENDS = {
    "00_environments": (),
    "01_train": (),
    "02_evaluate": ("01_train",),
    "03_tables": ("02_evaluate",),
    "04_figures": ("01_train", "02_evaluate"),
}
# Parameters that say how a stage runs, not what it produces: left out of its key.
RUNTIME_PARAMETERS = ("backend", "address")
# What each stage must leave behind, per folder of `paths` (02's results are listed by
# `evaluation.result_files`: the manifest, its CSVs and every trial's trajectory).
OUTPUTS = {
    "00_environments": {
        "figures": (
            "train_instance_views.png",
            "train_instance_map.png",
            "fig3_scenarios.png",
            "fig3_maps.png",
            "fig3_side.png",
            "fig3_lanes.png",
            "catalog.png",
            "materials.png",
        )
    },
    "01_train": {"models": ("policy.zip", "info.json"), "figures": ("training_curves.png",)},
    "02_evaluate": {},
    "03_tables": {
        "tables": (
            "table1.csv",
            "table1.md",
            "table1.tex",
            "sr_bootstrap.csv",
            "mean_sr.csv",
            "side_by_side.csv",
            "hard_suite.csv",
            "hard_suite.md",
            "calibration.csv",
            "apf_failures.csv",
        )
    },
    "04_figures": {"figures": ("sr_bars.png", "mean_sr.png", "sdod_bars.png", "ace_bars.png")},
}
# What a stage writes under names that depend on its parameters or its inputs, as patterns per
# folder: whatever matches is stamped too (hidden files are not outputs). 01's models folder
# holds the shipped policies, their logs and profiles (its own and each training seed's).
# training_curves.png, which 04 redraws from the same log, is 01's.
OUTPUT_PATTERNS = {
    "01_train": {"models": ("*", "seeds/seed_*/*")},
    "03_tables": {"tables": ("across_seeds.*",)},
    "04_figures": {"figures": ("fig5_*.png", "trial_*.mp4", "across_seeds.png")},
}


LOCK = ".mavca.lock"  # in the out-root: one pipeline at a time writes there
HOLDER = ".mavca.lock.json"  # beside it: who holds it


class StageError(cli.CLIError):
    """A stage's notebook raised; the message names the error and the kept notebook."""


class OutRootBusy(cli.CLIError):
    """Another pipeline holds the out-root and the caller would not wait (--no-wait)."""


def _write_holder(base: Path, profile: str, stage: str | None) -> None:
    holder = {"pid": os.getpid(), "profile": profile, "stage": stage, "since": time.time()}
    write_atomic(base / HOLDER, json.dumps(holder) + "\n")


def describe_holder(base: str | Path) -> str:
    """Who holds an out-root's lock, as its holder file says: "PID 12 (profile smoke, stage
    01_train)"."""
    try:
        holder = json.loads((Path(base) / HOLDER).read_text())
        return (
            f"PID {int(holder['pid'])} (profile {holder['profile']}, "
            f"stage {holder.get('stage') or 'none yet'})"
        )
    except (OSError, ValueError, KeyError, TypeError):
        return "another pipeline (its holder file is unreadable)"


@contextlib.contextmanager
def hold_out_root(base: Path, profile: str, wait: bool = True):
    """Hold the out-root's lock for the block; yields `mark(stage)`, which records the stage
    being run in the holder file. Busy: wait (saying once for whom), or raise OutRootBusy."""
    from filelock import FileLock, Timeout

    base.mkdir(parents=True, exist_ok=True)
    lock = FileLock(base / LOCK)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        line = f"out-root {base} is in use by {describe_holder(base)}"
        if not wait:
            raise OutRootBusy(f"{line}; not waiting (--no-wait)") from None
        print(f"waiting: {line}", flush=True)
        lock.acquire()
    try:
        _write_holder(base, profile, None)
        yield lambda stage: _write_holder(base, profile, stage)
    finally:
        (base / HOLDER).unlink(missing_ok=True)
        lock.release()


def check_stage(stage: str) -> str:
    """Accept a stage by full name ("02_evaluate"), number ("02", "2") or name ("evaluate")."""
    for s in STAGES:
        number, name = s.split("_", 1)
        if stage in (s, number, str(int(number)), name):
            return s
    raise ValueError(f"unknown stage {stage!r}; valid stages: {', '.join(STAGES)}")


def paths(profile: str, out_root: str | Path = ROOT) -> dict[str, Path]:
    """Where a profile's outputs live: under the repository root unless `out_root` says else.

    The shipped policy of a profile is read from (and, on --retrain, written to) `models`.
    """
    out = Path(out_root).resolve()
    return {
        "results": out / "data" / "results" / profile,
        "tables": out / "data" / "tables" / profile,
        "models": out / "data" / "models" / profile,
        "runs": out / "runs" / profile,
        "figures": out / "figures" / profile,
        "executed": out / "notebooks" / "executed" / profile,
        "stamps": out / "data" / "stamps" / profile,
    }


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def stage_parameters(
    profile: str,
    stage: str,
    retrain: bool = False,
    out_root: str | Path = ROOT,
    backend: str | None = None,
    address: str | None = None,
) -> dict:
    """The notebook parameters of one stage: the profile's values plus the output paths.

    A stage that declares `backend` gets `backend` (default: the profile's
    pipeline.evaluate.backend, else "process") and `address`.
    """
    spec = load_profile(check_profile_name(profile))
    import papermill as pm

    declared = pm.inspect_notebook(str(ROOT / "notebooks" / f"{stage}.ipynb"))
    params = dict(getattr(spec.pipeline, stage.split("_", 1)[1]))
    unknown = sorted(set(params) - set(declared))
    if unknown:
        raise ValueError(
            f"profile {profile!r} gives {stage} unknown parameters {unknown}; "
            f"valid: {sorted(declared)}"
        )
    where = {k: _rel(v) for k, v in paths(profile, out_root).items() if k in declared}
    params.update(where, profile=profile)
    if stage == "01_train":
        params["retrain"] = bool(retrain) or bool(params.get("retrain", False))
    if "backend" in declared:
        from mavca.evaluation import check_backend

        default = spec.pipeline.evaluate.get("backend", "process")
        params["backend"] = check_backend(backend or default)
        params["address"] = address
    return params


def _sources_hash() -> str:
    h = hashlib.sha256()
    for f in sorted((ROOT / "mavca").rglob("*")):
        if f.is_file() and f.suffix in (".py", ".yaml"):
            h.update(f.relative_to(ROOT).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def stage_key(profile: str, stage: str, params: dict, sources: str, stamps: Path) -> str:
    """The hash that decides whether a stage is up to date (how it runs is not part of it:
    RUNTIME_PARAMETERS)."""
    h = hashlib.sha256()
    h.update((ROOT / "notebooks" / f"{stage}.ipynb").read_bytes())
    made = {k: v for k, v in params.items() if k not in RUNTIME_PARAMETERS}
    h.update(json.dumps(made, sort_keys=True).encode())
    h.update(sources.encode())
    for dep in DEPENDS[stage]:
        stamp = stamps / f"{dep}.json"
        h.update(stamp.read_bytes() if stamp.exists() else b"missing")
    return h.hexdigest()


def stage_outputs(stage: str, where: dict[str, Path]) -> list[Path]:
    """The files a finished stage must have left (its executed notebook included), the
    training seeds' models (01) and results (02) that are there (mavca.sweep's folders), and
    whatever else it wrote (`OUTPUT_PATTERNS`)."""
    files = [where["executed"] / f"{stage}.ipynb"]
    for folder, names in OUTPUTS[stage].items():
        files += [where[folder] / name for name in names]
    if stage == "01_train":
        for seed_dir in sorted(where["models"].glob("seeds/seed_*")):
            files += [seed_dir / name for name in OUTPUTS[stage]["models"]]
    for folder, patterns in OUTPUT_PATTERNS.get(stage, {}).items():
        for pattern in patterns:
            found = where[folder].glob(pattern)
            files += sorted(p for p in found if p.is_file() and not p.name.startswith("."))
    if stage == "02_evaluate":
        from mavca import evaluation

        for out in [where["results"], *sorted(where["results"].glob("seeds/seed_*"))]:
            with contextlib.suppress(ValueError):  # an unreadable manifest: its stage is stale
                files += evaluation.result_files(out)
        files.append(where["results"] / "manifest.json")
    return list(dict.fromkeys(files))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _key_of(base: Path, path: Path) -> str:
    return path.relative_to(base).as_posix() if path.is_relative_to(base) else str(path)


def stale_reason(stage: str, key: str, where: dict[str, Path], base: Path) -> str | None:
    """None when the stage is current, else why it must run (one line)."""
    stamp = where["stamps"] / f"{stage}.json"
    if not stamp.exists():
        return "not run yet"
    try:
        record = json.loads(stamp.read_text())
        recorded_key, recorded = str(record["key"]), dict(record["outputs"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        return f"stamp {_rel(stamp)} is unreadable ({type(err).__name__}), so the stage is stale"
    if recorded_key != key:
        return "its notebook, parameters, library or inputs changed"
    for path in stage_outputs(stage, where):
        name = _key_of(base, path)
        if not path.exists():
            return f"output {_rel(path)} is missing"
        if name not in recorded:
            return f"output {_rel(path)} was not recorded by its last run"
    for name, digest in recorded.items():
        path = base / name
        if not path.exists():
            return f"output {_rel(path)} is missing"
        if _sha256(path) != digest:
            return f"output {_rel(path)} changed since the stage ran"
    return None


def check_writable(profile: str, out_root: str | Path) -> None:
    """Every output folder of `profile` under `out_root` can be created and written, or a
    CLIError naming the out-root and the folder."""
    for folder in paths(profile, out_root).values():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=folder):
                pass
        except OSError as err:
            raise cli.CLIError(
                f"cannot write the outputs under --out-root {Path(out_root)}: "
                f"{err.strerror or err} ({err.filename or folder})"
            ) from err


def preflight(profile: str, stages: list[str], retrain: bool, out_root: str | Path) -> None:
    """Fail before any trial is flown: the outputs must be writable, the policy present (with
    a depth encoder, for method apf_est)."""
    where = paths(profile, out_root)
    check_writable(profile, out_root)
    trains = stage_parameters(profile, "01_train", retrain, out_root)["retrain"]
    if "02_evaluate" in stages:
        params = stage_parameters(profile, "02_evaluate", retrain, out_root)
        extractor = load_profile(profile).policy.extractor
        if "apf_est" in params.get("methods", ()) and extractor != "pretrained":
            raise cli.CLIError(
                f"profile {profile!r}: method 'apf_est' flies on the policy's frozen depth "
                f"encoder, and extractor {extractor!r} has none (leave apf_est out of "
                "pipeline.evaluate.methods)"
            )
    if "02_evaluate" in stages and not (trains and "01_train" in stages):
        from mavca import models
        from mavca.evaluation import POLICY_METHODS

        policy = models.policy_path(where["models"])
        needs = [m for m in params.get("methods", ()) if m in POLICY_METHODS]
        if needs and not policy.exists():
            raise cli.CLIError(
                f"no policy at {_rel(policy)}: stage 02_evaluate needs one for method "
                f"'{needs[0]}' (run stage 01_train, or --retrain)"
            )


def run(
    profile: str = "cpu",
    retrain: bool = False,
    only: str | None = None,
    out_root: str | Path = ROOT,
    backend: str | None = None,
    address: str | None = None,
    wait: bool = True,
) -> list[str]:
    """Run the stages of a profile in order, skipping those that are current, holding the
    out-root's lock (`hold_out_root`; `wait=False`: OutRootBusy when another run holds it).

    Returns the stages that ran (not skipped). A stage whose notebook raises stops the run
    with a `StageError`. backend, address: how 01 and 02 run (see `stage_parameters`).
    """
    check_profile_name(profile)
    stages = [check_stage(only)] if only else list(STAGES)
    base = Path(out_root).resolve()
    check_writable(profile, base)
    with hold_out_root(base, profile, wait) as mark:
        return _run_stages(profile, stages, retrain, base, backend, address, mark)


def _run_stages(profile, stages, retrain, base, backend, address, mark) -> list[str]:  # noqa: ANN001
    """`run`'s work, under the out-root's lock."""
    where = paths(profile, base)
    preflight(profile, stages, retrain, base)
    ran = []
    sources = _sources_hash()
    t_start = time.time()
    for stage in stages:
        params = stage_parameters(profile, stage, retrain, base, backend, address)
        key = stage_key(profile, stage, params, sources, where["stamps"])
        reason = stale_reason(stage, key, where, base)
        if reason is None:
            print(f"[{stage}] up to date, skipped")
            continue
        print(f"[{stage}] running with profile {profile!r} ({reason})", flush=True)
        mark(stage)
        t0 = time.time()
        _execute(stage, params, where["executed"] / f"{stage}.ipynb")
        elapsed = time.time() - t0
        outputs = {_key_of(base, p): _sha256(p) for p in stage_outputs(stage, where) if p.exists()}
        stamp = {"key": key, "seconds": round(elapsed, 1), "outputs": outputs}
        write_atomic(where["stamps"] / f"{stage}.json", json.dumps(stamp, indent=1))
        missing = [_rel(p) for p in stage_outputs(stage, where) if not p.exists()]
        if missing:
            raise StageError(f"stage {stage} ran but did not write {', '.join(missing)}")
        ran.append(stage)
        print(f"[{stage}] done in {elapsed:.0f} s -> {_rel(where['executed'] / stage)}.ipynb")
    print(f"\nfinished in {time.time() - t_start:.0f} s")
    print(f"  tables:    {_rel(where['tables'])}/")
    print(f"  figures:   {_rel(where['figures'])}/")
    print(f"  notebooks: {_rel(where['executed'])}/")
    return ran


def _execute(stage: str, params: dict, executed: Path) -> None:
    """Run one notebook through papermill into `executed` (atomically); keep a failed one."""
    import papermill as pm

    with atomic_path(executed) as tmp:
        try:
            _execute_notebook(stage, params, tmp)
        except pm.PapermillExecutionError as err:
            failed = executed.with_suffix(".failed.ipynb")
            os.replace(tmp, failed)
            raise StageError(
                f"stage {stage} failed: {err.ename}: {err.evalue} (the notebook: {_rel(failed)})"
            ) from err
        strip_volatile(tmp)


def _execute_notebook(stage: str, params: dict, output: Path) -> None:
    """papermill; on Ctrl-C, SIGTERM or any error the kernel and everything it started are
    killed before the exception goes on (papermill would leave the kernel's worker pool)."""
    import papermill as pm

    with stopping.killing_what_it_starts():
        pm.execute_notebook(
            str(ROOT / "notebooks" / f"{stage}.ipynb"),
            str(output),
            parameters=params,
            cwd=str(ROOT),
            progress_bar=True,
            kernel_name="python3",
        )


# What papermill and Jupyter record that changes on every run although the results do not.
VOLATILE_PAPERMILL = ("start_time", "end_time", "duration", "input_path", "output_path")
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"  # progress bars: random ids, timings
KERNEL_CELL_FILE = re.compile(r"\S*ipykernel_\d+[/\\]\d+\.py")  # a cell's temporary file name


def strip_volatile(path: str | Path) -> None:
    """Drop an executed notebook's run-specific metadata, in place: papermill's times,
    durations and absolute paths, each cell's execution timestamps, and the progress-bar widgets
    (their state and outputs); the injected-parameters cell gets a fixed id. In printed text
    (warnings, tracebacks) the repository's own path becomes relative and a cell's temporary
    file name becomes "<cell>". Parameters, outputs and execution counts stay, so a rerun whose
    results are unchanged writes the same bytes."""
    nb = nbformat.read(str(path), as_version=4)
    for key in VOLATILE_PAPERMILL:
        nb.metadata.get("papermill", {}).pop(key, None)
    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        if "injected-parameters" in cell.metadata.get("tags", []):
            cell.id = "injected-parameters"  # papermill draws a new random id every run
        cell.metadata.pop("execution", None)
        for key in VOLATILE_PAPERMILL:
            cell.metadata.get("papermill", {}).pop(key, None)
        if "outputs" in cell:
            cell.outputs = [o for o in cell.outputs if WIDGET_VIEW not in o.get("data", {})]
            for out in cell.outputs:
                if "text" in out:
                    out.text = _relative_text(out.text)
                if "traceback" in out:
                    out.traceback = [_relative_text(line) for line in out.traceback]
    nbformat.write(nb, str(path))


def _relative_text(text: str) -> str:
    """Printed text without the repository's absolute path or a cell's temporary file name."""
    return KERNEL_CELL_FILE.sub("<cell>", text.replace(f"{ROOT}{os.sep}", ""))


def resolve_out_root(out_root: str | Path) -> Path:
    """--out-root against the caller's directory: reproduce.sh changes into the repository
    first and passes the caller's directory as $MAVCA_CALLER_CWD."""
    return (Path(os.environ.get("MAVCA_CALLER_CWD") or os.getcwd()) / out_root).resolve()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="mavca.pipeline", description="Reproduce the study: notebooks 00-04."
    )
    parser.add_argument("--profile", default="cpu", help=f"one of {', '.join(PROFILE_NAMES)}")
    parser.add_argument(
        "--retrain", action="store_true", help="train instead of using the shipped policy"
    )
    parser.add_argument("--only", default=None, help=f"run one stage: {', '.join(STAGES)}")
    parser.add_argument(
        "--backend",
        default=None,
        help="how training seeds and trials run: process or ray "
        "(default: the profile's pipeline.evaluate.backend)",
    )
    parser.add_argument(
        "--address", default=None, help='backend ray: a cluster to join ("auto" or HOST:PORT)'
    )
    parser.add_argument(
        "--out-root",
        default=str(ROOT),
        help="where data/, figures/ are written (relative: to the current directory)",
    )
    parser.add_argument(
        "--no-wait",
        action="store_true",
        help="when another pipeline is writing to the out-root, stop at once instead of waiting",
    )
    cli.add_debug_flag(parser)
    args = parser.parse_args(argv)
    try:
        check_profile_name(args.profile)
        if args.only:
            check_stage(args.only)
        if args.backend is not None:
            from mavca.evaluation import check_backend

            check_backend(args.backend)
    except ValueError as err:
        parser.error(str(err))
    out_root = resolve_out_root(args.out_root)
    run(
        args.profile,
        args.retrain,
        args.only,
        out_root,
        args.backend,
        args.address,
        wait=not args.no_wait,
    )


if __name__ == "__main__":
    sys.exit(cli.run(main, sys.argv[1:], "mavca.pipeline"))
