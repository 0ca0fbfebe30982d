"""Shipped policies: what lives in data/models/<profile>/ and how a training run gets there.

A shipped model folder holds `policy.zip` (an SB3 SAC model that takes the RGB frame and the
12-d state; its members LZMA-compressed, which `SAC.load` reads like any zip and which halves a
policy whose frozen encoder SB3 stores twice), `profile.yaml` (the profile it was trained
with), `progress.csv` (SB3's training log), `eval.csv` (held-out evaluations during training)
and `info.json` (seed, steps, wall time, the commit it was trained at, which checkpoint was
shipped). `replace_encoder` writes a copy of a policy with another frozen depth encoder (the
shipped cpu policies carry the domain-randomized one that way, docs/training.md).
"""

from __future__ import annotations

import copy
import json
import subprocess
import tempfile
import zipfile
from pathlib import Path

import pandas as pd

from mavca.atomic import atomic_path, copy_atomic, write_atomic

POLICY = "policy.zip"


def policy_path(model_dir: str | Path) -> Path:
    """The shipped policy file of a model folder."""
    return Path(model_dir) / POLICY


def has_policy(model_dir: str | Path) -> bool:
    return policy_path(model_dir).exists()


def copy_compressed(src: str | Path, dst: str | Path) -> None:
    """Copy an SB3 model zip to dst (atomically) with every member LZMA-compressed: the same
    bytes inside, so the same weights; SB3 stores its members uncompressed."""
    with zipfile.ZipFile(src) as zin, atomic_path(dst) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_LZMA) as zout:
            for info in zin.infolist():
                zout.writestr(info, zin.read(info), compress_type=zipfile.ZIP_LZMA)


def save_compressed(model, path: str | Path) -> None:  # noqa: ANN001 (an SB3 model)
    """`model.save` to path (atomically), its members LZMA-compressed (`copy_compressed`)."""
    with tempfile.TemporaryDirectory() as folder:
        saved = Path(folder) / POLICY
        model.save(saved)
        copy_compressed(saved, path)


def replace_encoder(
    policy_zip: str | Path, encoder_path: str | Path, out_zip: str | Path, any_layers: bool = False
) -> None:
    """Write a copy of a saved SAC policy whose frozen encoders (actor, critic and target
    critic) carry the weights of the encoder file `encoder_path` (`save_depth_encoder`); the
    heads are unchanged, so the control reads the new encoder's grid. Written atomically, its
    members LZMA-compressed as shipped policies are (`save_compressed`).

    By default the new encoder must have the same layers (a swap of weights). `any_layers`
    lets its convolutions differ (width, depth, kernels) as long as its image size, grid and
    head agree, so the heads read the same grid; the copy then builds the new layers when
    loaded, and each optimizer that held the old encoder (the actor's) is rebuilt over them, the
    heads' Adam moments kept.
    ValueError if the policy has no frozen encoder or the architectures do not agree."""
    from stable_baselines3 import SAC

    from mavca.policy import (
        PretrainedEncoderExtractor,
        encoder_architecture,
        encoder_config,
        frozen_encoders,
        load_depth_encoder,
    )

    model = SAC.load(str(policy_zip), device="cpu")
    new = load_depth_encoder(encoder_path)
    targets = frozen_encoders(model)
    if not targets:
        raise ValueError(f"{policy_zip}: no frozen DepthEncoder (extractor 'pretrained')")
    extractor_kwargs = model.policy_kwargs.get("features_extractor_kwargs", {})
    for encoder in targets:
        mine = encoder_architecture(encoder)
        theirs = encoder_architecture(new)
        if mine[:3] != theirs[:3] or (mine != theirs and not any_layers):
            raise ValueError(
                f"{encoder_path}: encoder for images {new.image_hw}, grid {new.grid}, head "
                f"{new.head_kind!r}; {policy_zip} needs {encoder.image_hw}, {encoder.grid}, "
                f"{encoder.head_kind!r}" + ("" if any_layers else " with the same layers")
            )
    if any_layers:
        extractors = {
            id(m): m for m in model.policy.modules() if isinstance(m, PretrainedEncoderExtractor)
        }
        for extractor in extractors.values():
            extractor.encoder = copy.deepcopy(new).requires_grad_(False).eval()
        config = {k: v for k, v in encoder_config(new).items() if k != "image_hw"}
        extractor_kwargs["encoder_kwargs"] = config  # grid, embed and head as before (checked)
        model.policy.features_extractor_kwargs = extractor_kwargs
        replaced = {id(p) for encoder in targets for p in encoder.parameters()}
        for net in (model.actor, model.critic):  # a critic holds the encoder if not shared
            old = net.optimizer
            if not any(id(p) in replaced for g in old.param_groups for p in g["params"]):
                continue
            net.optimizer = type(old)(net.parameters(), **old.defaults)  # as SB3 builds it
            kept = {id(p) for p in net.parameters()}
            for param, state in old.state.items():
                if id(param) in kept:  # the heads' tensors are the same objects
                    net.optimizer.state[param] = state
    else:
        for encoder in targets:
            encoder.load_state_dict(new.state_dict())
    # the weights travel in the zip: a copy naming an encoder file would load that file's
    extractor_kwargs.pop("encoder_path", None)
    save_compressed(model, out_zip)


def _commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def ship(
    run_dir: str | Path,
    model_dir: str | Path,
    profile: str,
    which: str = "best",
    commit: str | None = None,
) -> Path:
    """Copy a finished training run's policy and logs into a model folder (atomically per file).

    which: "best" ships the checkpoint that scored best on the held-out training-like corridors
    during training (never TL/TU/FP/PG), "final" the last one. commit: the commit the run was
    trained at (default: the current one, right for a run that just finished).
    """
    if which not in ("best", "final"):
        raise ValueError(f"which must be 'best' or 'final', got {which!r}")
    run, dest = Path(run_dir), Path(model_dir)
    src = run / ("best_policy.zip" if which == "best" else "policy.zip")
    if not src.exists():
        src = run / "policy.zip"
    if not src.exists():
        raise ValueError(f"{run} holds no trained policy (policy.zip); train first")
    dest.mkdir(parents=True, exist_ok=True)
    copy_compressed(src, dest / POLICY)
    for name in ("profile.yaml", "eval.csv", "train_info.json", "warm_start.json"):
        if (run / name).exists():
            copy_atomic(run / name, dest / name)
    progress = merged_progress(run)
    if progress is not None:
        write_atomic(dest / "progress.csv", progress.to_csv(index=False))
    meta = {"profile": profile, "shipped": src.name, "commit": commit or _commit()}
    if (run / "train_info.json").exists():
        meta.update(json.loads((run / "train_info.json").read_text()))
    write_atomic(dest / "info.json", json.dumps(meta, indent=1))
    return dest / POLICY


def merged_progress(run_dir: str | Path) -> pd.DataFrame | None:
    """SB3's progress.csv of every segment of a (resumed) run, logs/from_<step>/, in order."""
    parts = sorted(
        Path(run_dir).glob("logs/from_*/progress.csv"),
        key=lambda p: int(p.parent.name.split("_")[1]),
    )
    frames = [pd.read_csv(p) for p in parts if p.stat().st_size > 0]
    return pd.concat(frames, ignore_index=True) if frames else None


def info(model_dir: str | Path) -> dict:
    """The shipped model's info.json (empty if absent)."""
    path = Path(model_dir) / "info.json"
    return json.loads(path.read_text()) if path.exists() else {}


def training_log(model_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """(SB3 progress.csv, held-out eval.csv or None) of a shipped model.

    progress is empty when training ended before SB3 logged a first episode (a smoke run).
    """
    model_dir = Path(model_dir)
    path = model_dir / "progress.csv"
    progress = pd.read_csv(path) if path.exists() else pd.DataFrame()
    evals = model_dir / "eval.csv"
    return progress, (pd.read_csv(evals) if evals.exists() else None)


def load(model_dir: str | Path):
    """The shipped SB3 model, on the CPU."""
    from stable_baselines3 import SAC

    return SAC.load(policy_path(model_dir), device="cpu")
