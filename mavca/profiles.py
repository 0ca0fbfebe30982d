"""Training profiles: every hyperparameter of a run, typed, from one YAML file.

A profile is `mavca/profiles/<name>.yaml` (smoke, cpu, paper) or any YAML file of the same shape.
Its values live only in the YAML; this module says what each one means and checks it. Each
top-level section of the file is one frozen dataclass below (`EnvArgs` for `env:`, ...), one
field per key, each with its comment, in the manner of CleanRL's `Args`. To add a hyperparameter,
add a field to its section's dataclass and the key to every profile file: `load_profile` rejects
a file that misses or adds a key, or gives a value of the wrong type or outside the valid ones,
with a ValueError naming the valid choices.

    profile = load_profile("cpu")              # -> Profile
    profile.sac.batch_size                     # 256
    small = with_changes(profile, sac={"batch_size": 32}, total_steps=1000)
    profile.to_dict()                          # plain YAML-able data, as in the file
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import yaml

from mavca.expert import Expert, check_clearance_gain, check_path_gain, check_path_room
from mavca.paper import MAV_RADIUS

# The choices of the network sections; mavca.policy implements them (importing it here would
# import torch with every profile; tests/test_profiles.py checks that the two agree).
EXTRACTOR_NAMES = ("resnet34", "compact", "pretrained")  # = mavca.policy.EXTRACTORS
ENCODER_DRIVERS = ("critic", "actor")  # the loss that trains an encoder actor and critic share
DEPTH_HEADS = ("linear", "grid")  # what the pre-trained depth encoder gives SAC

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"
PROFILE_NAMES = ("smoke", "cpu", "paper")
DEVICES = ("cpu", "cuda", "auto")  # torch device of the SAC networks ("auto": cuda if present)
VEC_ENVS = ("dummy", "subproc")
DRIVERS = (*ENCODER_DRIVERS, "separate")  # "separate": one encoder each (SB3's default)


def check_training_seeds(seeds: Any, name: str = "training_seeds") -> tuple[int, ...]:
    """A list of distinct training seeds (integers >= 0, possibly none), or ValueError."""
    if not isinstance(seeds, list | tuple) or not all(
        isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in seeds
    ):
        raise ValueError(f"{name} must be a list of integers >= 0, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{name} lists a seed more than once: {list(seeds)}")
    return tuple(int(k) for k in seeds)


def check_profile_name(name: str) -> str:
    """Return the name of a shipped profile, or raise ValueError naming the valid ones."""
    if name not in PROFILE_NAMES:
        raise ValueError(f"unknown profile {name!r}; valid profiles: {', '.join(PROFILE_NAMES)}")
    return name


# --- The sections ------------------------------------------------------------------------------


class _Section:
    """Type checking shared by the sections: run after the dataclass __init__.

    Integers are accepted where a float is expected, lists where a tuple is expected (YAML has
    no tuples); anything else of the wrong type is a ValueError. `check` adds the value rules.
    """

    section: ClassVar[str]

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            where = f"{self.section}.{f.name}" if self.section else f.name
            value = _coerce(getattr(self, f.name), hints[f.name], where)
            object.__setattr__(self, f.name, value)
        self.check()

    def check(self) -> None:
        """Value rules of the section (ValueError); none by default."""


@dataclass(frozen=True)
class EnvArgs(_Section):
    """`env:` the training env (mavca/Teleop-v0 or any env with its spaces and kwargs)."""

    section: ClassVar[str] = "env"

    id: str
    """gymnasium id of the env"""
    scenario: str
    """world of every training episode ("train": a new random corridor at each reset)"""
    v_d: float
    """requested speed during training [m/s] (Sec. IV-A.1)"""
    image_size: tuple[int, int]
    """(height, width) of the camera image [px]"""
    eval_noise: bool
    """start offset and jerk noise of Sec. IV-C also during training"""
    n_envs: int
    """parallel training envs"""
    vec_env: str
    """how they run: "dummy" (one process) or "subproc" (one process each)"""
    kwargs: dict[str, Any]
    """further keyword arguments of the env"""

    def check(self) -> None:
        _choice(self.vec_env, VEC_ENVS, "env.vec_env")
        _positive(self.n_envs, "env.n_envs")
        if not all(n >= 8 for n in self.image_size):
            raise ValueError(
                "env.image_size must be [height, width], integers >= 8; "
                f"got {list(self.image_size)}"
            )

    def gym_kwargs(self, **overrides: Any) -> dict[str, Any]:
        """Keyword arguments of gym.make for this env, with `overrides` applied last."""
        return {
            "scenario": self.scenario,
            "v_d": self.v_d,
            "image_size": self.image_size,
            "eval_noise": self.eval_noise,
            **self.kwargs,
            **overrides,
        }


@dataclass(frozen=True)
class PolicyArgs(_Section):
    """`policy:` the actor-critic networks (Fig. 2)."""

    section: ClassVar[str] = "policy"

    extractor: str
    """image encoder: "resnet34", "compact" (trained end to end) or "pretrained" (frozen)"""
    extractor_kwargs: dict[str, Any]
    """keyword arguments of the encoder (empty for "pretrained": see the pretrain section)"""
    net_arch: tuple[int, ...]
    """hidden layers of the actor and critic MLPs"""
    encoder_driver: str
    """which loss trains a shared encoder: "critic", "actor", or "separate" encoders"""

    def check(self) -> None:
        _choice(self.extractor, EXTRACTOR_NAMES, "policy.extractor")
        _choice(self.encoder_driver, DRIVERS, "policy.encoder_driver")


@dataclass(frozen=True)
class SacArgs(_Section):
    """`sac:` arguments of Stable-Baselines3's SAC."""

    section: ClassVar[str] = "sac"

    learning_rate: float
    """Adam learning rate of actor, critic and entropy coefficient"""
    buffer_size: int
    """replay buffer capacity [transitions]"""
    batch_size: int
    """minibatch size of a gradient step"""
    learning_starts: int
    """transitions collected before the first gradient step"""
    train_freq: int
    """vector-env steps between updates"""
    gradient_steps: int
    """gradient steps per update"""
    gamma: float
    """discount factor"""
    tau: float
    """soft update coefficient of the target critic"""
    ent_coef: str | float
    """entropy coefficient ("auto": learned)"""
    target_entropy: str | float
    """target entropy of the learned coefficient ("auto": -dim(action))"""

    def check(self) -> None:
        for key in ("buffer_size", "batch_size", "train_freq", "gradient_steps"):
            _positive(getattr(self, key), f"sac.{key}")


@dataclass(frozen=True)
class EvalArgs(_Section):
    """`eval:` the held-out evaluation during training (keeps the best checkpoint)."""

    section: ClassVar[str] = "eval"

    freq: int
    """evaluate every this many env steps"""
    n_worlds: int
    """held-out training-like corridors, one episode each (never TL1-TL4)"""
    first_seed: int
    """generator seed of the first held-out corridor (and reset seed of its episode)"""
    eval_noise: bool
    """start offset and jerk noise of Sec. IV-C in these episodes"""

    def check(self) -> None:
        _positive(self.freq, "eval.freq")


@dataclass(frozen=True)
class RandomizeArgs(_Section):
    """`pretrain.randomize:` domain randomization of the encoder's training frames
    (mavca.randomization), so that it reads geometry, not the look of the training corridors.
    Per episode: the world (corridor or open field, distractors), its textures, the light and
    the background; per frame: the camera pose (image and depth at the same pose) and the
    image's photometry. Held-out objects, materials, barriers and filler are never drawn."""

    section: ClassVar[str] = "pretrain.randomize"
    unit_keys: ClassVar[tuple[str, ...]] = ("light_tint", "brightness", "channel_gain")  # in [0, 1]

    plain_fraction: float
    """share of episodes drawn as the env draws them (no randomization at all)"""
    open_field_fraction: float
    """share of episodes flown in an open field (scenes.open_field) instead of a corridor"""
    distractors: tuple[int, int]
    """extra random boxes, cylinders and spheres per world, inclusive range"""
    distractor_size: tuple[float, float]
    """[m] range of a distractor's half extents (radius of the round ones)"""
    texture_fraction: float
    """probability that a material of the world is drawn with a texture of the bank"""
    texture_bank: int
    """randomized textures made per collection, drawn from per material and episode"""
    procedural_fraction: float
    """share of the bank that are procedural patterns (the rest: recoloured training materials)"""
    hue_shift: float
    """[turns] hue rotation of a recoloured training material ~ U(-hue_shift, hue_shift)"""
    texture_saturation: tuple[float, float]
    """range of the saturation scale of a recoloured training material"""
    texture_value: tuple[float, float]
    """range of the brightness scale of a recoloured training material"""
    light_elevation_deg: tuple[float, float]
    """[deg] range of the light's elevation above the horizon (its azimuth is uniform)"""
    light_ambient: tuple[float, float]
    """range of the ambient coefficient (the env's: 0.45)"""
    light_diffuse: tuple[float, float]
    """range of the diffuse coefficient (the env's: 0.55)"""
    light_specular: tuple[float, float]
    """range of the specular coefficient (the env's: 0.02)"""
    light_tint: float
    """light colour: each channel 1 - U(0, light_tint) (0: white)"""
    background_fraction: float
    """probability that what lies beyond the far plane (sky, corridor end) is a random colour"""
    camera_position_std: float
    """[m] camera jitter per axis, std (clipped at 2 std, inside the MAV's collision sphere)"""
    camera_angle_std_deg: float
    """[deg] camera jitter of roll, pitch and yaw, std (clipped at 2 std)"""
    photometric_fraction: float
    """share of frames whose image is jittered (brightness ... blur below)"""
    brightness: float
    """additive brightness ~ U(-brightness, brightness), as a fraction of full scale"""
    contrast: tuple[float, float]
    """range of the contrast scale about the frame's mean"""
    saturation: tuple[float, float]
    """range of the saturation scale (0: grey)"""
    gamma: tuple[float, float]
    """range of the gamma exponent"""
    channel_gain: float
    """per-channel gain ~ U(1 - channel_gain, 1 + channel_gain) (white balance)"""
    pixel_noise_std: tuple[float, float]
    """[grey levels of 255] range of the frame's Gaussian pixel noise std"""
    blur_fraction: float
    """share of jittered frames that are also blurred"""
    blur_sigma_px: tuple[float, float]
    """[px] range of the Gaussian blur's std"""

    def check(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_fraction") or f.name in self.unit_keys:
                if not 0.0 <= value <= 1.0:
                    raise ValueError(f"pretrain.randomize.{f.name} must be in [0, 1]")
            elif isinstance(value, tuple) and not 0 <= value[0] <= value[1]:
                raise ValueError(f"pretrain.randomize.{f.name} must be [lo, hi] with 0 <= lo <= hi")
        _positive(self.texture_bank, "pretrain.randomize.texture_bank")
        if not 0.0 <= self.hue_shift <= 0.5:
            raise ValueError("pretrain.randomize.hue_shift must be in [0, 0.5] turns")
        if not self.light_elevation_deg[1] <= 90.0:
            raise ValueError("pretrain.randomize.light_elevation_deg must lie in [0, 90]")
        if not 0.0 <= 2.0 * self.camera_position_std < MAV_RADIUS:
            raise ValueError(
                f"pretrain.randomize.camera_position_std must be in [0, {MAV_RADIUS / 2}) m: "
                "the jittered camera stays inside the MAV's collision sphere"
            )
        if not self.camera_angle_std_deg >= 0.0:
            raise ValueError("pretrain.randomize.camera_angle_std_deg must be >= 0")


@dataclass(frozen=True)
class PretrainArgs(_Section):
    """`pretrain:` the supervised depth encoder of extractor "pretrained" (mavca.pretrain)."""

    section: ClassVar[str] = "pretrain"

    n_frames: int
    """camera frames collected in random training corridors"""
    max_episode_steps: int
    """longest episode of the collection"""
    noise_std: tuple[float, float]
    """range of the AR(1) jerk perturbation's std (action units), drawn per episode"""
    noise_rho: float
    """AR(1) coefficient of the perturbation"""
    apf_fraction: float
    """share of episodes flown by APF-CATF (the rest by the tracking cascade alone)"""
    grid: tuple[int, int]
    """(rows, cols) of the coarse depth target: per-cell minimum depth"""
    depth_max: float
    """[m] proximity target 1 - min(d, depth_max) / depth_max"""
    embed_dim: int
    """size of the embedding SAC sees (rows * cols with head "grid")"""
    head: str
    """"linear": SAC sees a learnt embedding; "grid": it sees the predicted depth grid"""
    channels: tuple[int, ...]
    """conv layers' channels"""
    kernels: tuple[int, ...]
    """conv layers' kernel sizes"""
    strides: tuple[int, ...]
    """conv layers' strides"""
    epochs: int
    """passes over the training frames"""
    batch_size: int
    """minibatch size of the fit"""
    learning_rate: float
    """Adam learning rate of the fit"""
    val_fraction: float
    """share of frames (the last ones flown) held out to validate"""
    seed: int
    """seed of the collection and the fit"""
    randomize: RandomizeArgs | None = None
    """domain randomization of the collected frames (null: off, the frames the env draws);
    optional, so that profiles saved before it load as off"""

    def check(self) -> None:
        for key in ("n_frames", "max_episode_steps", "epochs", "batch_size"):
            _positive(getattr(self, key), f"pretrain.{key}")
        _choice(self.head, DEPTH_HEADS, "pretrain.head")
        if self.head == "grid" and self.embed_dim != self.grid[0] * self.grid[1]:
            raise ValueError(
                f"pretrain.embed_dim must be rows * cols = {self.grid[0] * self.grid[1]} "
                f"with head 'grid' (the policy sees the grid), got {self.embed_dim}"
            )
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"pretrain.val_fraction must be in (0, 1), got {self.val_fraction}")


@dataclass(frozen=True)
class WarmStartArgs(_Section):
    """`warm_start:` the privileged expert's demonstrations and DAgger before SAC
    (mavca.imitation); the expert is used in training only, never deployed."""

    section: ClassVar[str] = "warm_start"

    demo_steps: int
    """expert steps flown (perturbed) for the encoder and the first behaviour cloning"""
    dagger_rounds: int
    """rounds of DAgger after the first fit"""
    dagger_steps: int
    """steps flown per DAgger round (by the actor, or the expert with probability beta)"""
    beta: float
    """probability that a DAgger episode is flown by the expert"""
    speeds: tuple[float, float]
    """[m/s] v_d of each warm-start episode ~ U(lo, hi)"""
    noise_std: tuple[float, float]
    """range of the demonstrations' AR(1) perturbation std (action units), drawn per episode"""
    noise_rho: float
    """AR(1) coefficient of that perturbation"""
    bc_epochs: int
    """passes over the aggregated data per behaviour-cloning fit"""
    bc_batch_size: int
    """minibatch of the fit"""
    bc_learning_rate: float
    """Adam learning rate of the fit"""
    log_std: float
    """the actor's log std after the fit (state-independent), where SAC starts from"""
    critic_warmup_steps: int
    """critic-only gradient steps on the warm-start transitions before SAC starts"""
    bc_weight: float
    """weight of the behaviour-cloning term in SAC's actor loss while fine-tuning, on the warm
    start's expert-labelled states (mavca.train.BCRegularizedSAC; 0: plain SAC)"""
    workers: int
    """processes that fly the warm-start episodes"""
    refit_epochs: int
    """after the last DAgger round, the encoder's fit continues for this many epochs on the
    demonstrations and every DAgger frame, then the actor is fitted on the new features (0: no
    refit)"""
    refit_round_epochs: int
    """after each DAgger round but the last, the encoder's fit continues for this many epochs on
    the demonstrations and the DAgger frames so far, so that the next round is flown with it
    (0: the encoder changes only after the last round)"""
    expert_temperature: float
    """softmin temperature of the expert's labels (mavca.expert; higher: smoother labels)"""
    expert_clearance_gain: float
    """weight of the clearance penalty in the expert plan's edge cost (mavca.expert; higher:
    the plan keeps more room around obstacles)"""
    expert_path_gain: float
    """weight [1/m^2] of the rollouts' squared distance to the plan's path, added to the
    candidates' scores (mavca.expert; 0: the cost-to-go alone)"""
    expert_path_room: float
    """the path term counts only where the plan's room is at least this [m] (0: everywhere)"""
    expert_structure_clearance: bool
    """whether the floor, walls and ceiling count in the plan's clearance penalty (false: only
    the placed obstacles do; the structure still blocks)"""

    def expert_settings(self) -> dict:
        """`Expert`'s keyword arguments from the `expert_*` keys: the one place they are
        mapped (a plain dict, so that warm-start workers can be sent it)."""
        return dict(
            temperature=self.expert_temperature,
            clearance_gain=self.expert_clearance_gain,
            path_gain=self.expert_path_gain,
            structure_clearance=self.expert_structure_clearance,
            path_room=self.expert_path_room,
        )

    def expert(self) -> Expert:
        """The privileged expert these settings describe (as the warm start flies it)."""
        return Expert(**self.expert_settings())

    def check(self) -> None:
        for key in ("demo_steps", "dagger_steps", "bc_epochs", "bc_batch_size", "workers"):
            _positive(getattr(self, key), f"warm_start.{key}")
        if not self.expert_temperature >= 0.0:
            raise ValueError(
                f"warm_start.expert_temperature must be >= 0, got {self.expert_temperature}"
            )
        check_clearance_gain(self.expert_clearance_gain, "warm_start.expert_clearance_gain")
        check_path_gain(self.expert_path_gain, "warm_start.expert_path_gain")
        check_path_room(self.expert_path_room, "warm_start.expert_path_room")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"warm_start.beta must be in [0, 1], got {self.beta}")
        if not self.bc_weight >= 0.0:
            raise ValueError(f"warm_start.bc_weight must be >= 0, got {self.bc_weight}")
        if not self.refit_epochs >= 0:
            raise ValueError(f"warm_start.refit_epochs must be >= 0, got {self.refit_epochs}")
        if not self.refit_round_epochs >= 0:
            raise ValueError(
                f"warm_start.refit_round_epochs must be >= 0, got {self.refit_round_epochs}"
            )
        if not 0.0 < self.speeds[0] <= self.speeds[1]:
            raise ValueError(f"warm_start.speeds must be 0 < lo <= hi, got {self.speeds}")


@dataclass(frozen=True)
class PipelineArgs(_Section):
    """`pipeline:` notebook parameters per stage of mavca.pipeline (checked there against the
    parameters each notebook declares). A stage left out gets none."""

    section: ClassVar[str] = "pipeline"

    environments: dict[str, Any] = field(default_factory=dict)
    """notebooks/00_environments"""
    train: dict[str, Any] = field(default_factory=dict)
    """notebooks/01_train"""
    evaluate: dict[str, Any] = field(default_factory=dict)
    """notebooks/02_evaluate"""
    tables: dict[str, Any] = field(default_factory=dict)
    """notebooks/03_tables"""
    figures: dict[str, Any] = field(default_factory=dict)
    """notebooks/04_figures"""

    def check(self) -> None:
        for stage in ("train", "evaluate"):
            section = getattr(self, stage)
            if "training_seeds" in section:
                check_training_seeds(section["training_seeds"], f"pipeline.{stage}.training_seeds")
        if "backend" in self.evaluate:
            from mavca.evaluation import BACKENDS

            _choice(self.evaluate["backend"], BACKENDS, "pipeline.evaluate.backend")
        for method in self.evaluate.get("methods", ()):
            from mavca.evaluation import METHODS

            _choice(method, METHODS, "pipeline.evaluate.methods entry")


@dataclass(frozen=True)
class Profile(_Section):
    """A whole profile: the top-level keys, then one field per section."""

    section: ClassVar[str] = ""

    name: str
    """the profile's name"""
    seed: int
    """seed of SAC (networks, replay sampling, env resets)"""
    total_steps: int
    """env steps of the whole run"""
    torch_threads: int
    """torch CPU threads of the training process"""
    device: str
    """torch device of the SAC networks: cpu, cuda or auto"""
    checkpoint_freq: int
    """write model + replay buffer every this many env steps"""
    memory_fraction: float
    """the replay buffer may take at most this share of the free memory"""
    env: EnvArgs
    policy: PolicyArgs
    sac: SacArgs
    eval: EvalArgs
    pretrain: PretrainArgs | None
    """null unless policy.extractor is "pretrained" """
    pipeline: PipelineArgs = field(default_factory=PipelineArgs)
    warm_start: WarmStartArgs | None = None
    """null: SAC starts from scratch; needs extractor "pretrained" """

    def check(self) -> None:
        _choice(self.device, DEVICES, "device")
        for key in ("total_steps", "torch_threads", "checkpoint_freq"):
            _positive(getattr(self, key), key)
        if not 0 < self.memory_fraction <= 1:
            raise ValueError(f"memory_fraction must be in (0, 1], got {self.memory_fraction}")
        pretrained = self.policy.extractor == "pretrained"
        if pretrained != (self.pretrain is not None):
            raise ValueError(
                "the 'pretrain' section is required for, and only for, extractor 'pretrained'"
            )
        if self.warm_start is not None and not pretrained:
            raise ValueError("the 'warm_start' section needs extractor 'pretrained'")
        if pretrained and self.policy.extractor_kwargs:
            raise ValueError(
                "extractor 'pretrained' takes its architecture from 'pretrain': "
                "leave extractor_kwargs {}"
            )

    @property
    def pretrained(self) -> bool:
        """True when SAC trains on the features of a frozen, pre-trained encoder."""
        return self.policy.extractor == "pretrained"

    def to_dict(self) -> dict[str, Any]:
        """The profile as plain data (dicts, lists, scalars), in the file's key order."""
        return _plain(self)


# --- Loading -----------------------------------------------------------------------------------

ProfileSource = str | Path | Mapping | Profile  # a shipped name, a YAML path, the file's data

# Options removed because no profile turned them on, with the value every saved run has: a
# saved profile (data/models/*/profile.yaml) that holds one at that value still loads.
REMOVED_KEYS: dict[str, Any] = {
    "pretrain.augment": [],
    "pretrain.near_weight": 0.0,
    "warm_start.bc_near_weight": 0.0,
    "warm_start.privileged_critic": False,
    "warm_start.offline_fraction": None,
    "warm_start.expert_rollouts": "switch",
    "warm_start.expert_reach": None,
    "sac.optimize_memory_usage": False,
    "pretrain.loss": "mse",
    "pretrain.relative_floor": 0.1,
}


def drop_removed_keys(spec: Any, strict: bool = True) -> Any:
    """A copy of a profile's data without the REMOVED_KEYS that hold their old value. Another
    value is a ValueError (strict) or kept, so that a comparison reports it."""
    if not isinstance(spec, Mapping):
        return spec
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in spec.items()}
    for dotted, off in REMOVED_KEYS.items():
        section, key = dotted.split(".")
        part = out.get(section)
        if not isinstance(part, dict) or key not in part:
            continue
        if part[key] == off:
            del part[key]
        elif strict:
            raise ValueError(
                f"{dotted} was removed (no profile used it); only its old value {off!r} is "
                f"accepted, got {part[key]!r}"
            )
    return out


def load_profile(profile: ProfileSource) -> Profile:
    """A checked profile from a shipped name, a YAML path, a mapping of the file's shape, or a
    Profile (returned as is)."""
    if isinstance(profile, Profile):
        return profile
    if isinstance(profile, Mapping):
        spec = profile
    elif str(profile) in PROFILE_NAMES:
        spec = yaml.safe_load((PROFILES_DIR / f"{profile}.yaml").read_text())
    elif str(profile).endswith((".yaml", ".yml")) and Path(profile).is_file():
        spec = yaml.safe_load(Path(profile).read_text())
    else:
        raise ValueError(
            f"unknown profile {profile!r}; valid profiles: {', '.join(PROFILE_NAMES)} "
            "(or a path to a .yaml file, or a mapping)"
        )
    return _build(Profile, drop_removed_keys(spec), "profile")


def with_changes(profile: ProfileSource, **changes: Any) -> Profile:
    """A new, checked profile with some values changed.

    A change of a section given as a dict updates only the keys it names
    (`sac={"batch_size": 32}`); any other value replaces the key's value (`pretrain=None`).
    All changes are applied before the profile is checked.
    """
    spec = load_profile(profile).to_dict()
    for key, value in changes.items():
        if isinstance(value, Mapping) and isinstance(spec.get(key), dict):
            spec[key].update(value)
        else:
            spec[key] = value
    return _build(Profile, spec, "profile")


def _build(cls: type, spec: Any, where: str) -> Any:
    """cls(**spec) after checking the keys; nested sections are built the same way."""
    if not isinstance(spec, Mapping):
        raise ValueError(f"{where} must be a mapping, got {type(spec).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    optional = {
        n
        for n, f in fields.items()
        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
    }
    required = set(fields) - optional
    missing, unknown = sorted(required - set(spec)), sorted(set(spec) - set(fields))
    if missing or unknown:
        raise ValueError(
            f"{where}: missing keys {missing}, unknown keys {unknown}; valid keys: {sorted(fields)}"
        )
    hints = typing.get_type_hints(cls)
    values = {}
    for key, value in spec.items():
        section = _section_type(hints[key])
        if section is not None and value is not None:
            value = _build(section, value, f"{where}.{key}")
        values[key] = value
    return cls(**values)


def _section_type(hint: Any) -> type | None:
    """The dataclass in a hint like `EnvArgs` or `PretrainArgs | None`, else None."""
    for arm in typing.get_args(hint) or (hint,):
        if dataclasses.is_dataclass(arm):
            return arm
    return None


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """`value` as the annotated type (int -> float, list -> tuple), or ValueError."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arm in args:
            try:
                return _coerce(value, arm, where)
            except ValueError:
                pass
        names = " or ".join(_type_name(a) for a in args)
        raise ValueError(f"{where} must be {names}, got {value!r}")
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        raise ValueError(f"{where} must be a {hint.__name__} section, got {value!r}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where} must be a list, got {value!r}")
        kinds = [args[0]] * len(value) if args[-1] is Ellipsis else list(args)
        if len(kinds) != len(value):
            raise ValueError(f"{where} must be a list of {len(kinds)} values, got {value!r}")
        return tuple(
            _coerce(v, k, f"{where}[{i}]")
            for i, (v, k) in enumerate(zip(value, kinds, strict=True))
        )
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{where} must be a mapping, got {value!r}")
        return dict(value)
    if isinstance(value, bool) and hint is not bool:
        raise ValueError(f"{where} must be {hint.__name__}, got {value!r}")
    if hint is float and isinstance(value, int):
        return float(value)
    if not isinstance(value, hint):
        raise ValueError(f"{where} must be {hint.__name__}, got {value!r}")
    return value


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", str(hint))


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _choice(value: str, valid: tuple, name: str) -> None:
    if value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")


def _positive(value: int, name: str) -> None:
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value}")
