"""The reproduction pipeline: five papermill-executed notebooks, one profile, skipped when fresh.

    python -m mavca.pipeline [--profile smoke|cpu|paper] [--retrain] [--only STAGE]

Each stage is a notebook in notebooks/ executed with the parameters of the profile's `pipeline`
section (mavca/profiles/<profile>.yaml). A stage is skipped when its stamp matches: the hash of
the notebook, its parameters, the library's sources and the stamps of the stages it reads. The
executed notebook (its parameters in its metadata, as papermill records them) is stored under
notebooks/executed/<profile>/. Outputs go to data/*/<profile>/ and figures/<profile>/.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

from mavca.atomic import write_atomic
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
    profile: str, stage: str, retrain: bool = False, out_root: str | Path = ROOT
) -> dict:
    """The notebook parameters of one stage: the profile's values plus the output paths."""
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
    return params


def _sources_hash() -> str:
    h = hashlib.sha256()
    for f in sorted((ROOT / "mavca").rglob("*")):
        if f.is_file() and f.suffix in (".py", ".yaml"):
            h.update(f.relative_to(ROOT).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def stage_key(profile: str, stage: str, params: dict, sources: str, stamps: Path) -> str:
    """The hash that decides whether a stage is up to date."""
    h = hashlib.sha256()
    h.update((ROOT / "notebooks" / f"{stage}.ipynb").read_bytes())
    h.update(json.dumps(params, sort_keys=True).encode())
    h.update(sources.encode())
    for dep in DEPENDS[stage]:
        stamp = stamps / f"{dep}.json"
        h.update(stamp.read_bytes() if stamp.exists() else b"missing")
    return h.hexdigest()


def run(
    profile: str = "cpu",
    retrain: bool = False,
    only: str | None = None,
    out_root: str | Path = ROOT,
) -> list[str]:
    """Run the stages of a profile in order, skipping those whose stamp is current.

    Returns the stages that ran (not skipped).
    """
    import papermill as pm

    check_profile_name(profile)
    stages = [check_stage(only)] if only else list(STAGES)
    where = paths(profile, out_root)
    ran = []
    sources = _sources_hash()
    t_start = time.time()
    for stage in stages:
        params = stage_parameters(profile, stage, retrain, out_root)
        key = stage_key(profile, stage, params, sources, where["stamps"])
        stamp = where["stamps"] / f"{stage}.json"
        executed = where["executed"] / f"{stage}.ipynb"
        if stamp.exists() and executed.exists() and json.loads(stamp.read_text())["key"] == key:
            print(f"[{stage}] up to date, skipped")
            continue
        print(f"[{stage}] running with profile {profile!r}", flush=True)
        t0 = time.time()
        executed.parent.mkdir(parents=True, exist_ok=True)
        tmp = executed.with_suffix(".running.ipynb")
        pm.execute_notebook(
            str(ROOT / "notebooks" / f"{stage}.ipynb"),
            str(tmp),
            parameters=params,
            cwd=str(ROOT),
            progress_bar=True,
            kernel_name="python3",
        )
        os.replace(tmp, executed)
        elapsed = time.time() - t0
        write_atomic(stamp, json.dumps({"key": key, "seconds": round(elapsed, 1)}, indent=1))
        ran.append(stage)
        print(f"[{stage}] done in {elapsed:.0f} s -> {_rel(executed)}", flush=True)
    print(f"\nfinished in {time.time() - t_start:.0f} s")
    print(f"  tables:    {_rel(where['tables'])}/")
    print(f"  figures:   {_rel(where['figures'])}/")
    print(f"  notebooks: {_rel(where['executed'])}/")
    return ran


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Reproduce the study: notebooks 00-04.")
    parser.add_argument("--profile", default="cpu", help=f"one of {', '.join(PROFILE_NAMES)}")
    parser.add_argument(
        "--retrain", action="store_true", help="train instead of using the shipped policy"
    )
    parser.add_argument("--only", default=None, help=f"run one stage: {', '.join(STAGES)}")
    parser.add_argument("--out-root", default=str(ROOT), help="where data/, figures/ are written")
    args = parser.parse_args(argv)
    try:
        check_profile_name(args.profile)
        if args.only:
            check_stage(args.only)
    except ValueError as err:
        parser.error(str(err))
    run(args.profile, args.retrain, args.only, args.out_root)


if __name__ == "__main__":
    main(sys.argv[1:])
