"""Checkpoints of a training run, and whether a run may be resumed with a profile.

A checkpoint is model_<step>.zip + buffer_<step>.pkl in out_dir/checkpoints, named by
latest.json; every file is written to a temporary name and renamed (`mavca.atomic`), so a crash
never leaves a half-written checkpoint behind latest.json. A run resumes only with the profile
it was saved with (`check_same_profile`), up to keys added or removed since at their old value.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from mavca.atomic import atomic_path, write_atomic
from mavca.profiles import Profile, drop_removed_keys
from mavca.sac import model_class


def save_atomic(model: SAC, path: Path) -> None:
    """model.save(path), written to a temporary name and renamed."""
    with atomic_path(path) as tmp:  # tmp ends in .zip: SB3 appends nothing
        model.save(tmp)


class AtomicCheckpoint(BaseCallback):
    """Every `freq` steps (and at the end): model + replay buffer, then `latest.json` points at
    them. Each file is written to a temporary name and renamed, so a crash never leaves a
    half-written checkpoint behind `latest.json`."""

    def __init__(self, ckpt_dir: Path, freq: int) -> None:
        super().__init__()
        self.ckpt_dir, self.freq = ckpt_dir, freq
        self.next_save = 0

    def _on_training_start(self) -> None:
        self.next_save = (self.num_timesteps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_save:
            save_checkpoint(self.model, self.ckpt_dir)
            self.next_save += self.freq
        return True


def save_checkpoint(model: SAC, ckpt_dir: Path) -> Path:
    """Write model_<step>.zip and buffer_<step>.pkl, point latest.json at them, drop older ones."""
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    step = model.num_timesteps
    model_path, buffer_path = ckpt_dir / f"model_{step}.zip", ckpt_dir / f"buffer_{step}.pkl"
    save_atomic(model, model_path)
    with atomic_path(buffer_path) as tmp:  # tmp ends in .pkl: SB3 appends nothing
        model.save_replay_buffer(tmp)
    write_atomic(
        ckpt_dir / "latest.json",
        json.dumps({"step": step, "model": model_path.name, "buffer": buffer_path.name}),
    )
    for old in list(ckpt_dir.glob("model_*.zip")) + list(ckpt_dir.glob("buffer_*.pkl")):
        if old not in (model_path, buffer_path):
            old.unlink()
    return model_path


def latest_checkpoint(ckpt_dir: Path) -> dict | None:
    """The content of latest.json (step, model, buffer) or None; ValueError naming the file
    when it, or a file it points to, is missing or damaged."""
    latest = ckpt_dir / "latest.json"
    if not latest.is_file():
        return None
    try:
        record = json.loads(latest.read_text())
        files = {k: ckpt_dir / str(record[k]) for k in ("model", "buffer")}
    except (UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{latest}: not a readable checkpoint record ({err})") from None
    for kind, path in files.items():
        if not path.is_file():
            raise ValueError(f"{latest} names {kind} {path}, which does not exist")
    if not zipfile.is_zipfile(files["model"]):
        raise ValueError(f"checkpoint {files['model']} is damaged (not a zip file)")
    with files["buffer"].open("rb") as f:
        if f.read(1) != b"\x80":  # every pickle from protocol 2 on starts so
            raise ValueError(f"checkpoint {files['buffer']} is damaged (not a pickle)")
    return record


def load_checkpoint(ckpt_dir: Path, latest: dict, venv: VecEnv, profile: Profile) -> SAC:
    """The model and replay buffer latest.json names; ValueError naming the file that fails."""
    path = ckpt_dir / latest["model"]
    try:
        model = model_class(profile).load(path, env=venv, device=profile.device)
        path = ckpt_dir / latest["buffer"]
        model.load_replay_buffer(path)
    except Exception as err:  # SB3 raises whatever the damaged bytes trigger
        reason = f"{type(err).__name__}: {err}"
        raise ValueError(f"checkpoint {path} cannot be loaded ({reason})") from err
    return model


RESUMABLE_KEYS = ("total_steps", "pipeline")
# Keys added to the profiles after runs were saved, with the value that gives the behaviour
# those runs had: a saved profile without one is read with that value.
ADDED_KEYS = {
    "warm_start.refit_epochs": 0,
    "warm_start.refit_round_epochs": 0,
}


def profile_differences(saved: Path, profile: Profile) -> list[str]:
    """The hyperparameters (dotted keys) where `profile` differs from the one saved with a run,
    leaving out RESUMABLE_KEYS. Keys added since (ADDED_KEYS) or removed since (REMOVED_KEYS)
    count as equal at the value the run had; a removed key at another value is a difference."""
    try:
        old = yaml.safe_load(saved.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f"{saved}: cannot read the run's profile ({err})") from None
    old = drop_removed_keys(old, strict=False)
    for dotted, value in ADDED_KEYS.items():
        section, key = dotted.split(".")
        if isinstance(old, dict) and isinstance(old.get(section), dict):
            old[section].setdefault(key, value)
    new = profile.to_dict()
    return [k for k in _diff_keys(old, new) if k.split(".")[0] not in RESUMABLE_KEYS]


def check_same_profile(saved: Path, profile: Profile) -> None:
    """ValueError naming every hyperparameter where `profile` differs from the run's own."""
    differ = profile_differences(saved, profile)
    if differ:
        raise ValueError(
            f"--resume: the profile differs from the run's ({saved}) in {', '.join(differ)}; "
            "resume with the run's profile, or train into another --out"
        )


def _diff_keys(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        keys = sorted(set(old) | set(new), key=str)
        return [d for k in keys for d in _diff_keys(old.get(k), new.get(k), f"{prefix}{k}.")]
    if isinstance(old, list | tuple) and isinstance(new, list | tuple):
        old, new = list(old), list(new)
    return [] if old == new else [prefix.rstrip(".")]
