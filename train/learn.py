"""``agv train``: PPO, SAC or TD3 (stable-baselines3) on the AGV envs, readable top to bottom.

    agv train --scenario random_road circle --total-timesteps 2000000 --seed 0
    agv train --config run.json            # a JSON file of the fields below replaces the flags
    agv train --config train/configs/sac_25hz_fast_voltage.json --seed 1   # SAC's shipped recipe
    agv train --resume runs/<run>          # continue an interrupted run from its last checkpoint
    agv train --scenario agv_env/Highway-v0 --n-envs 8 --batch-size 256   # a highway-env id

Every run writes ``<out>/<scenario>__<mode>__<algo>__s<seed>__<time>/``: ``args.json``,
``sessions.json`` (the command of each session, the one that started the run first), ``tb/``
(TensorBoard), ``checkpoints/<timesteps>/`` (:mod:`train.checkpoints`: the model with its
optimizers, the VecNormalize statistics, the training env mid-episode, SAC's and TD3's replay
buffer, the timestep count and the RNG states; ``latest.json`` names the newest complete one),
``model.zip`` and ``vecnormalize.pkl`` at the end, ``training.json`` and ``curve.png``. Every
file is written atomically, so a run killed at any moment (Ctrl-C or SIGKILL) resumes from its
last checkpoint, loses at most one checkpoint interval, and ends exactly as the uninterrupted run
would have (bit for bit on the CPU). A Ctrl-C of PPO also keeps the updates since the last
checkpoint (it saves the start of the interrupted rollout); SAC and TD3 update after every few
steps, so they go back to the last checkpoint instead.

Observations are normalized (``VecNormalize``) for every algorithm; rewards are scaled for PPO
only: an off-policy replay buffer would mix transitions scaled by different running statistics.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agv_env import ACTION_MODES, make_config, resolve_env
from agv_env.config import scaled_ranges
from agv_env.files import write_json_atomic
from agv_env.params import resolve_params
from agv_env.validation import choice, finite, integer, nonnegative, positive
from train.checkpoints import (
    REPLAY_BUFFER_FILE,
    latest_checkpoint,
    load_env_state,
    restore_rng_state,
    restore_snapshot,
    save_checkpoint,
    save_model,
    take_snapshot,
)
from train.plots import plot_curve
from train.smooth import add_smoothness


def arg(default: Any, help: str) -> Any:
    """A :class:`TrainArgs` field: its default and the ``--help`` of its flag (field metadata, so
    the help works from an installed wheel too)."""
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: copy.deepcopy(default), metadata={"help": help})
    return field(default=default, metadata={"help": help})


@dataclass
class TrainArgs:
    """Everything a run is: one flag per field (``agv train --help``), or a JSON file of them."""

    algo: str = arg("ppo", "the algorithm (stable-baselines3): ppo, sac or td3")
    scenario: list[str] = arg(
        ["random_road"],
        "scenario name(s); a list makes every reset draw one (never train on an evaluation scenario alone)")
    action_mode: str = arg("voltage", "action mode of the env: voltage, setpoint or ideal")
    randomize: bool = arg(
        True,
        "domain randomization of the vehicle at every reset (mass, yaw inertia, cornering stiffness)")
    randomize_scale: dict[str, Any] = arg(
        {},
        "randomize's ranges as multipliers [low, high] of the nominal vehicle's fields (JSON), replacing or adding "
        "to the defaults (mass and yaw inertia 0.9-1.1, cornering stiffness 0.5-1.0), "
        'e.g. {"cornering_stiffness_front": [0.4, 1.0]}')
    horizon: float = arg(20.0, "episode length [s]")
    env_options: dict[str, Any] = arg(
        {},
        "more env keyword arguments (JSON on the command line), e.g. scenario_weights, scenario_options, "
        "initial_noise, reward_weights, params")
    obs_lowpass: dict[str, Any] = arg(
        {},
        "{observation field: time constant [s]} (JSON): each named field low-pass filtered (first order, restarted "
        "at each episode start) appended to the observation, a slow memory of offsets, e.g. "
        '{"lateral_error": 2.0}; the trained policy\'s predict applies the same filter (train/lowpass.py)')
    obs_fine: dict[str, Any] = arg(
        {},
        "{observation field: scale [its unit]} (JSON): each named field appended once more as tanh(field / scale), "
        "its resolution near 0 kept through normalization, e.g. {\"lateral_error\": 0.1}; the trained policy's "
        "predict appends the same (train/fine.py)")
    mirror: float = arg(
        0.0,
        "the probability that a training episode is reflected left for right (observation and steering negated "
        "where a reflection negates them; train/mirror.py), drawn per episode; 0.5 makes the data symmetric")
    symmetrize: bool = arg(
        False,
        "the trained policy acts symmetrized left for right, (pi(o) + M pi(M o)) / 2 with the reflections of "
        "mirror (train/mirror.py), in its predict (agv bench, rollout, play); the updates and the evaluations "
        "during training are of the policy as trained")
    total_timesteps: int = arg(1_000_000, "env steps to train for, all sub-envs together")
    n_envs: int = arg(64, "sub-envs of the batched SB3 VecEnv")
    seed: int = arg(0, "seed of everything: Python, numpy, torch and the envs")
    learning_rate: float = arg(3e-4, "Adam step size (at the start, with lr_schedule linear)")
    lr_schedule: str = arg(
        "linear",
        "constant, or linear: decays to 0 at total_timesteps (keeps the late updates from undoing the policy)")
    n_steps: int = arg(128, "PPO: steps per sub-env per rollout (a rollout is n_steps * n_envs transitions)")
    batch_size: int = arg(2048, "minibatch size of an update (PPO: of its rollout; SAC, TD3: of the replay buffer)")
    n_epochs: int = arg(10, "PPO: passes over each rollout")
    gamma: float = arg(0.99, "discount factor")
    gae_lambda: float = arg(0.95, "PPO: GAE lambda")
    clip_range: float = arg(0.2, "PPO: clipping parameter")
    ent_coef: float = arg(0.0, "PPO: entropy bonus coefficient (SAC tunes its own temperature: 'auto')")
    net_arch: list[int] | dict[str, list[int]] = arg(
        [64, 64],
        "hidden layers of every network, or of each apart in a --config file: {\"pi\": [...], \"qf\": [...]} "
        "(SAC, TD3: actor and critics), {\"pi\": [...], \"vf\": [...]} (PPO: policy and value)")
    log_std_init: float = arg(
        0.0,
        "PPO: initial log standard deviation of the Gaussian policy (0: std 1, the whole normalized action range)")
    buffer_size: int = arg(300_000, "SAC, TD3: replay buffer size [transitions]")
    learning_starts: int = arg(10_000, "SAC, TD3: env steps of random actions before the first update")
    train_freq: int = arg(1, "SAC, TD3: vector-env steps between updates (each step is n_envs transitions)")
    gradient_steps: int = arg(1, "SAC, TD3: gradient steps per update (-1: one per transition collected)")
    tau: float = arg(0.005, "SAC, TD3: soft update coefficient of the target networks")
    action_noise: float = arg(0.1, "TD3: std of the Gaussian exploration noise on the normalized action")
    target_entropy: float = arg(
        -1.0, "SAC: the entropy its temperature is tuned to hold, per action dimension (-1: SB3's 'auto'); "
        "lower, narrower exploration noise")
    smooth_temporal: float = arg(
        0.0, "SAC, TD3: weight of the temporal smoothness term on the actor (CAPS, train/smooth.py; 0: off)")
    smooth_spatial: float = arg(
        0.0, "SAC, TD3: weight of the spatial smoothness term on the actor (CAPS, train/smooth.py; 0: off)")
    smooth_sigma: float = arg(0.05, "SAC, TD3: std of the spatial term's perturbation [normalized observation units]")
    checkpoint_every: int = arg(
        100_000,
        "checkpoint interval [env steps]; at most this much is lost on an interruption")
    eval_every: int = arg(
        100_000,
        "evaluation interval [env steps] on held-aside roads (seeds the training never uses)")
    eval_episodes: int = arg(16, "episodes per evaluation")
    init_from: str = arg(
        "",
        "a run or policy folder (model.zip, vecnormalize.pkl) of the same algorithm and networks whose weights and "
        "observation statistics start this run, a fine-tuning stage ('{seed}' in it: this run's seed); "
        "SAC's temperature goes on from the source's; optimizers, reward scaling and replay buffer start afresh")
    out: str = arg("runs", "folder the run folder is created in")
    progress_bar: bool = arg(True, "show a progress bar (tqdm / rich)")


LR_SCHEDULES = ("constant", "linear")
ALGOS = ("ppo", "sac", "td3")
OFF_POLICY = ("sac", "td3")
INIT_FILE = "init_from.json"  # in a run folder: the folder and model hash its weights started from
SESSIONS_FILE = "sessions.json"  # in a run folder: the command of each session, the one that started it first


class LinearSchedule:
    """SB3 schedule: ``start`` times the progress remaining (1 at the start, 0 at the end)."""

    def __init__(self, start: float) -> None:
        self.start = start

    def __call__(self, progress_remaining: float) -> float:
        return self.start * progress_remaining


EVAL_SEED = 1_000_000  # held-aside roads: training sub-envs are seeded from seed .. seed + n_envs - 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per :class:`TrainArgs` field, its metadata the help; plus --config and --resume."""
    for f in dataclasses.fields(TrainArgs):
        flag = "--" + f.name.replace("_", "-")
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        text = f"{f.metadata['help']} (default: {default})"
        if isinstance(default, dict):
            parser.add_argument(flag, type=json.loads, default=None, help=text)
        elif isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=f.metadata["help"])
        elif isinstance(default, list):
            kind = type(default[0]) if default else str
            parser.add_argument(flag, nargs="+", type=kind, default=None, help=text)
        else:
            parser.add_argument(flag, type=type(default), default=None, help=text)
    parser.add_argument("--config", help="JSON file of TrainArgs fields; flags given as well override it")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint")


def args_from_namespace(ns: argparse.Namespace) -> TrainArgs:
    """TrainArgs from a config file (if any) overridden by the flags given; validated."""
    values: dict[str, Any] = {}
    if getattr(ns, "config", None):
        try:
            values = json.loads(Path(ns.config).read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot read config {ns.config!r}: {exc}") from exc
        names = {f.name for f in dataclasses.fields(TrainArgs)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"config {ns.config!r}: unknown field(s) {unknown}; valid: {', '.join(sorted(names))}")
    for f in dataclasses.fields(TrainArgs):
        given = getattr(ns, f.name, None)
        if given is not None:
            values[f.name] = given
    args = TrainArgs(**values)
    validate(args)
    return args


def validate(args: TrainArgs) -> None:
    """Every field, and the env they describe (a bad key or value raises ValueError naming it)."""
    choice("algo", args.algo, ALGOS)
    choice("lr_schedule", args.lr_schedule, LR_SCHEDULES)
    choice("action_mode", args.action_mode, ACTION_MODES)
    resolve_env(run_scenario(args))
    for name in ("total_timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every", "eval_every",
                 "eval_episodes", "buffer_size", "train_freq"):
        integer(name, getattr(args, name), 1)
    integer("learning_starts", args.learning_starts, 0)
    positive("learning_rate", args.learning_rate)
    if not 0.0 < finite("gamma", args.gamma) <= 1.0:
        raise ValueError(f"gamma must be a discount factor in (0, 1], got {args.gamma!r}")
    if not 0.0 <= finite("gae_lambda", args.gae_lambda) <= 1.0:
        raise ValueError(f"gae_lambda must be in [0, 1], got {args.gae_lambda!r}")
    positive("clip_range", args.clip_range)
    nonnegative("ent_coef", args.ent_coef)
    finite("log_std_init", args.log_std_init)
    validate_net_arch(args)
    if args.gradient_steps != -1:
        integer("gradient_steps", args.gradient_steps, 1)
    if not (0.0 < args.tau <= 1.0):
        raise ValueError(f"tau must be in (0, 1], got {args.tau!r}")
    finite("target_entropy", args.target_entropy)
    if args.algo != "sac" and args.target_entropy != TrainArgs.target_entropy:
        raise ValueError(f"target_entropy is SAC's (its temperature's target), not {args.algo}'s")
    if not (math.isfinite(args.action_noise) and args.action_noise >= 0.0):
        raise ValueError(f"action_noise must be a finite std >= 0, got {args.action_noise!r}")
    for name, weight in (("smooth_temporal", args.smooth_temporal), ("smooth_spatial", args.smooth_spatial)):
        if not (math.isfinite(weight) and weight >= 0.0):
            raise ValueError(f"{name} must be a finite weight >= 0, got {weight!r}")
    if not (math.isfinite(args.smooth_sigma) and args.smooth_sigma > 0.0):
        raise ValueError(f"smooth_sigma must be a finite std > 0, got {args.smooth_sigma!r}")
    if args.algo == "ppo" and (args.smooth_temporal or args.smooth_spatial):
        raise ValueError("smooth_temporal and smooth_spatial regularize an off-policy actor: algo sac or td3, not ppo")
    if args.algo == "ppo" and args.batch_size > args.n_steps * args.n_envs:
        raise ValueError(f"batch_size ({args.batch_size}) must be <= n_steps * n_envs ({args.n_steps * args.n_envs})")
    if not isinstance(args.env_options, dict):
        raise ValueError(f"env_options must be a JSON object of env keyword arguments, got {args.env_options!r}")
    taken = sorted(set(args.env_options) & set(OWN_ENV_KEYS))
    if taken:
        raise ValueError(f"env_options may not set {taken}: they have their own fields ({', '.join(OWN_ENV_KEYS)})")
    validate_randomize_scale(args)
    if args.obs_lowpass:
        from train.lowpass import validate_lowpass

        validate_lowpass(args.obs_lowpass)
    if args.obs_fine:
        from train.fine import validate_fine

        validate_fine(args.obs_fine)
    if args.mirror:
        from train.mirror import validate_mirror

        validate_mirror(args.mirror)
    if args.init_from:
        init_source(args)
    kwargs = run_env_kwargs(args)
    env = resolve_env(kwargs.pop("scenario"))
    if env.highway:
        import gymnasium as gym

        if args.mirror or args.symmetrize:
            raise ValueError(f"mirror and symmetrize reflect the core ids' observation (agv_env/Tracking-v0 and its "
                             f"named ids); {env.env_id}'s is highway-env's, which they cannot reflect: leave mirror "
                             f"at 0 and symmetrize off")
        gym.make(env.env_id, **kwargs).close()
    else:
        make_config({**env.kwargs, **kwargs})


NET_ARCH_KEYS = {"ppo": ("pi", "vf"), "sac": ("pi", "qf"), "td3": ("pi", "qf")}  # SB3's names of the networks


def validate_net_arch(args: TrainArgs) -> None:
    """A dict ``net_arch`` names exactly the algorithm's networks (SB3 would ignore a misspelt one
    or fail on a missing one deep in its constructor); a list is every network's. Each is a list
    of hidden-layer widths, integers >= 1 (an empty list: no hidden layer)."""
    arch = args.net_arch
    if isinstance(arch, dict):
        keys = NET_ARCH_KEYS[args.algo]
        if set(arch) != set(keys):
            raise ValueError(f"net_arch for {args.algo} as a dict needs exactly the keys {list(keys)}, got "
                             f"{sorted(arch)}; or give one list of layer widths for every network")
        networks = {f"net_arch[{key!r}]": layers for key, layers in arch.items()}
    else:
        networks = {"net_arch": arch}
    for name, layers in networks.items():
        if not isinstance(layers, list):
            raise ValueError(f"{name} must be a list of layer widths, got {layers!r}")
        for i, width in enumerate(layers):
            integer(f"{name}[{i}] (a layer width)", width, 1)


OWN_ENV_KEYS = ("scenario", "action_mode", "randomize", "horizon")
MIRROR_SEED_TAG = 0x6D6972  # the mirror draws' generator: [tag, seed], apart from the envs' own streams


def init_source(args: TrainArgs) -> Path:
    """The folder ``init_from`` names for this run's seed, checked: it holds a model of the run's
    algorithm and its VecNormalize statistics."""
    from train.trained import saved_algorithm

    folder = Path(args.init_from.replace("{seed}", str(args.seed)))
    missing = [name for name in ("model.zip", "vecnormalize.pkl") if not (folder / name).is_file()]
    if missing:
        raise ValueError(f"init_from {str(folder)!r} is not a run or policy folder: no {' or '.join(missing)}")
    algo = saved_algorithm(folder / "model.zip")
    if algo != args.algo:
        raise ValueError(f"init_from {str(folder)!r} holds a {algo} model; this run trains {args.algo}")
    return folder


def warm_start(model: Any, env: Any, folder: Path) -> dict[str, Any]:
    """Load the weights of ``folder``'s model into ``model``'s networks (and SAC's temperature,
    where both have one) and its observation statistics into ``env`` (a VecNormalize); returns what
    ``training.json`` records of it."""
    import hashlib
    import pickle

    import torch
    from stable_baselines3.common.save_util import load_from_zip_file

    data, params, variables = load_from_zip_file(folder / "model.zip", device="cpu")
    saved_space = data.get("observation_space") if data else None
    if saved_space is not None and saved_space.shape != env.observation_space.shape:
        raise ValueError(f"init_from {str(folder)!r}: observations of shape {saved_space.shape}, "
                         f"this run's env has {env.observation_space.shape}")
    try:
        model.policy.load_state_dict(params["policy"])
    except RuntimeError as exc:  # another net_arch: missing, unexpected or mis-shaped tensors
        saved = (data or {}).get("policy_kwargs", {}).get("net_arch")
        raise ValueError(f"init_from {str(folder)!r}: its networks ({saved}) do not match this run's "
                         f"net_arch {model.policy_kwargs.get('net_arch')}") from exc
    if getattr(model, "log_ent_coef", None) is not None and variables and "log_ent_coef" in variables:
        # SAC's temperature goes on from the source's: a fresh one (1.0) would be hundreds of times
        # a trained policy's and drown the reward in entropy for the first tens of thousands of updates
        with torch.no_grad():
            model.log_ent_coef.copy_(variables["log_ent_coef"])
    with open(folder / "vecnormalize.pkl", "rb") as f:
        source = pickle.load(f)  # unpickles: load only folders you trust, as with load_policy
    env.obs_rms = copy.deepcopy(source.obs_rms)
    digest = hashlib.sha256((folder / "model.zip").read_bytes()).hexdigest()
    return {"path": str(folder), "model_sha256": digest}


def validate_randomize_scale(args: TrainArgs) -> None:
    """``randomize_scale`` needs ``randomize`` on and one nominal vehicle to multiply (its ranges
    are checked by :func:`agv_env.config.scaled_ranges`)."""
    scale = args.randomize_scale
    if not isinstance(scale, dict):
        raise ValueError(f"randomize_scale must be a JSON object {{field: [low, high]}}, got {scale!r}")
    if scale and not args.randomize:
        raise ValueError("randomize_scale needs randomize on (it sets randomize's ranges)")
    if scale and isinstance(args.env_options.get("params"), (list, tuple)):
        raise ValueError("randomize_scale needs one nominal vehicle: env_options.params must not be a list")


def run_randomize(args: TrainArgs) -> bool | dict[str, tuple[float, float]] | None:
    """The env's ``randomize`` of a run: None (off), True (the defaults) or, with ``randomize_scale``,
    the absolute ranges of the nominal vehicle (``env_options.params``, the thesis vehicle by default)."""
    if not args.randomize:
        return None
    if not args.randomize_scale:
        return True
    return scaled_ranges(args.randomize_scale, resolve_params(args.env_options.get("params")))


def run_scenario(args: TrainArgs) -> str | list[str]:
    """The scenario of a run: its one name or highway-env id, or the list each reset draws from."""
    return args.scenario[0] if len(args.scenario) == 1 else list(args.scenario)


def run_env_kwargs(args: TrainArgs) -> dict[str, Any]:
    """The env keyword arguments of a run (training and evaluation envs alike), ``scenario``
    included (:func:`agv_env.resolve_env` says which env it is)."""
    return {"scenario": run_scenario(args), "action_mode": args.action_mode,
            "randomize": run_randomize(args), "horizon": args.horizon, **args.env_options}


def run_vec_env(args: TrainArgs, n: int, training: bool = False) -> Any:
    """The SB3 VecEnv of a run: the batched adapter over the core, or for a highway-env id SB3's
    DummyVecEnv of its single envs; the training env (``training``) with ``mirror`` under
    :class:`train.mirror.MirrorVecEnv`; with ``obs_lowpass``, under :class:`train.lowpass.LowPassVecEnv`
    (which then filters what the policy sees, reflected or not); with ``obs_fine``, under
    :class:`train.fine.FineVecEnv` after that."""
    kwargs = run_env_kwargs(args)
    env = resolve_env(kwargs.pop("scenario"))
    venv: Any
    if not env.highway:
        from agv_env.sb3 import TrackingVecEnv

        venv = TrackingVecEnv(n, full_info=False, **env.kwargs, **kwargs)
    else:
        import gymnasium as gym
        from stable_baselines3.common.vec_env import DummyVecEnv

        def one() -> Any:
            return gym.make(env.env_id, **kwargs)

        venv = DummyVecEnv([one] * n)
    if training and args.mirror:
        from train.mirror import MirrorVecEnv

        venv = MirrorVecEnv(venv, args.mirror, seed=[MIRROR_SEED_TAG, args.seed])
    if args.obs_lowpass:
        from train.lowpass import LowPassVecEnv

        venv = LowPassVecEnv(venv, args.obs_lowpass)
    if args.obs_fine:
        from train.fine import FineVecEnv

        venv = FineVecEnv(venv, args.obs_fine)
    return venv


def run_name(args: TrainArgs) -> str:
    name = "+".join(s.replace("/", "-") for s in args.scenario)
    return f"{name}__{args.action_mode}__{args.algo}__s{args.seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def _callbacks(run_dir: Path, args: TrainArgs, eval_env: Any, clock: Any) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    snapshots = args.algo not in OFF_POLICY  # an off-policy rollout is a few steps: no copy per rollout

    class Checkpoint(BaseCallback):  # type: ignore[misc]
        """At the start of a rollout (the update just done): for PPO a snapshot in memory, which
        a Ctrl-C saves, and a checkpoint on disk every interval."""

        def __init__(self) -> None:
            super().__init__()
            self.last = -1
            self.snapshot: Any = None

        def _on_training_start(self) -> None:
            self.last = int(self.model.num_timesteps)

        def _on_rollout_start(self) -> None:
            if snapshots:
                self.snapshot = take_snapshot(self.model)
            if self.model.num_timesteps - self.last >= args.checkpoint_every:
                save_checkpoint(run_dir, self.model, clock())
                self.last = int(self.model.num_timesteps)

        def _on_step(self) -> bool:
            return True

    class SameEpisodes(EvalCallback):  # type: ignore[misc]
        """Every evaluation on the same held-aside episodes (reseeded), so the curve compares
        policies, not draws of roads and initial errors. A resumed run continues the log of the
        earlier sessions (up to the checkpoint it resumes from) instead of overwriting it."""

        def _on_training_start(self) -> None:
            super()._on_training_start()
            # evaluate at the same timesteps as the uninterrupted run: n_calls counts vector steps
            self.n_calls = int(self.model.num_timesteps) // self.training_env.num_envs
            saved = run_dir / "eval" / "evaluations.npz"
            if saved.is_file():
                data = np.load(saved)
                keep = data["timesteps"] <= self.model.num_timesteps
                self.evaluations_timesteps = [int(t) for t in data["timesteps"][keep]]
                self.evaluations_results = [list(r) for r in data["results"][keep]]
                self.evaluations_length = [list(n) for n in data["ep_lengths"][keep]]

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(EVAL_SEED)
            return bool(super()._on_step())

    evaluate = SameEpisodes(eval_env, n_eval_episodes=args.eval_episodes,
                            eval_freq=max(1, args.eval_every // args.n_envs), log_path=str(run_dir / "eval"),
                            best_model_save_path=None, deterministic=True, verbose=0)
    return [Checkpoint(), evaluate]


# --- the run ----------------------------------------------------------------------------------
def train(args: TrainArgs, resume: str | Path | None = None, command: str | None = None,
          name: str | None = None) -> Path:
    """Train (or resume) a run; returns its folder.

    :param resume: a run folder to continue from its last checkpoint (its ``args.json`` is the run)
    :param command: this session's command line, added to the run's ``sessions.json`` (and so to
        ``training.json``)
    :param name: the run folder's name under ``args.out`` (default :func:`run_name`: scenarios,
        mode, algorithm, seed and start time)
    """
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    sessions: list[str | None] = []
    if resume is not None:
        run_dir = Path(resume)
        try:
            args = TrainArgs(**json.loads((run_dir / "args.json").read_text()))
        except (OSError, ValueError, TypeError) as exc:
            raise ValueError(f"{str(run_dir)!r} is not a run folder (no readable args.json): {exc}") from exc
        ckpt = latest_checkpoint(run_dir)
        # a run from before the sessions file began with a command that was not recorded
        sessions = (json.loads((run_dir / SESSIONS_FILE).read_text()) if (run_dir / SESSIONS_FILE).is_file()
                    else [None])
    else:
        validate(args)
        run_dir = Path(args.out) / (name or run_name(args))
        run_dir.mkdir(parents=True, exist_ok=False)
        write_json_atomic(run_dir / "args.json", dataclasses.asdict(args))
        ckpt = None
    sessions.append(command)
    write_json_atomic(run_dir / SESSIONS_FILE, sessions)

    # --- seeding: everything random below draws from these ---------------------------------
    set_random_seed(args.seed)  # Python, numpy, torch
    saved = load_env_state(ckpt) if ckpt is not None else None  # a resumed run's env, mid-episode
    venv = saved[0] if saved else run_vec_env(args, args.n_envs, training=True)
    if saved is None:
        venv.seed(args.seed)
    eval_raw = run_vec_env(args, args.eval_episodes)
    eval_raw.seed(EVAL_SEED)
    # ------------------------------------------------------------------------------------------

    algorithm = algorithm_class(args.algo)
    wall0 = 0.0
    if ckpt is None:
        env = VecNormalize(venv, gamma=args.gamma, norm_reward=args.algo not in OFF_POLICY)
        model = algorithm("MlpPolicy", env, **algorithm_kwargs(args, env.action_space), seed=args.seed, device="cpu",
                          tensorboard_log=str(run_dir / "tb"), verbose=0)
        if args.init_from:
            try:
                write_json_atomic(run_dir / INIT_FILE, warm_start(model, env, init_source(args)))
            except ValueError:
                shutil.rmtree(run_dir)  # nothing trained yet: no half-made run folder left behind
                raise
    else:
        env = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv)
        if saved:  # continue the saved episodes from the saved observation: no reset
            for key, value in saved[1].items():
                setattr(env, key, value)
        # the schedule from the run's own fields, not unpickled (its module path may have moved)
        model = algorithm.load(ckpt / "model.zip", env=env, device="cpu", tensorboard_log=str(run_dir / "tb"),
                               force_reset=saved is None, custom_objects={"learning_rate": learning_rate(args)})
        if args.algo in OFF_POLICY:
            model.load_replay_buffer(ckpt / REPLAY_BUFFER_FILE)
        state = json.loads((ckpt / "state.json").read_text())
        restore_rng_state(state["rng"], env, envs=saved is None)
        wall0 = float(state.get("wall_s", 0.0))
    if args.smooth_temporal or args.smooth_spatial:  # on the optimizer, not in the file: again after a load
        add_smoothness(model, args.smooth_temporal, args.smooth_spatial, args.smooth_sigma)
    start = time.perf_counter()

    def clock() -> float:  # training wall time over every session of the run [s]
        return wall0 + time.perf_counter() - start

    eval_env = VecNormalize(VecMonitor(eval_raw), training=False, norm_reward=False, gamma=args.gamma)
    remaining = args.total_timesteps - int(model.num_timesteps)
    if remaining > 0:
        callbacks = _callbacks(run_dir, args, eval_env, clock)
        try:
            model.learn(remaining, callback=callbacks,
                        reset_num_timesteps=ckpt is None, tb_log_name=args.algo, progress_bar=args.progress_bar)
        except KeyboardInterrupt:  # Ctrl-C: keep what was learned since the last checkpoint too
            # the rollout (or update) in progress is dropped: the run goes back to its start, where
            # the snapshot was taken, so the resumed run repeats it exactly
            if callbacks[0].snapshot is not None:
                restore_snapshot(model, callbacks[0].snapshot)
                save_checkpoint(run_dir, model, clock())
            raise
    save_checkpoint(run_dir, model, clock())
    save_model(run_dir, model)
    init = json.loads((run_dir / INIT_FILE).read_text()) if (run_dir / INIT_FILE).is_file() else None
    write_json_atomic(run_dir / "training.json",
                      training_record(args, model, clock(), sessions, init))
    plot_curve(run_dir)
    return run_dir


def learning_rate(args: TrainArgs) -> Any:
    """The run's learning rate: a :class:`LinearSchedule` or a constant."""
    return LinearSchedule(args.learning_rate) if args.lr_schedule == "linear" else args.learning_rate


def algorithm_class(algo: str) -> Any:
    """stable-baselines3's class of ``algo`` (ppo, sac, td3)."""
    import stable_baselines3

    return getattr(stable_baselines3, choice("algo", algo, ALGOS).upper())


def algorithm_kwargs(args: TrainArgs, action_space: Any) -> dict[str, Any]:
    """The constructor arguments of ``args.algo`` from the run's fields (each algorithm's own)."""
    common = {"learning_rate": learning_rate(args), "batch_size": args.batch_size, "gamma": args.gamma,
              "policy_kwargs": {"net_arch": copy.deepcopy(args.net_arch)}}  # SB3 keeps it
    if args.algo == "ppo":
        common["policy_kwargs"]["log_std_init"] = args.log_std_init
        return {**common, "n_steps": args.n_steps, "n_epochs": args.n_epochs, "gae_lambda": args.gae_lambda,
                "clip_range": args.clip_range, "ent_coef": args.ent_coef}
    off = {**common, "buffer_size": args.buffer_size, "learning_starts": args.learning_starts,
           "train_freq": args.train_freq, "gradient_steps": args.gradient_steps, "tau": args.tau}
    if args.algo == "sac":
        if args.target_entropy == TrainArgs.target_entropy:
            return {**off, "ent_coef": "auto"}  # SB3's own target, -1 per action dimension
        return {**off, "ent_coef": "auto", "target_entropy": args.target_entropy * int(np.prod(action_space.shape))}
    from stable_baselines3.common.noise import NormalActionNoise

    n = int(np.prod(action_space.shape))
    noise = NormalActionNoise(np.zeros(n), args.action_noise * np.ones(n)) if args.action_noise > 0 else None
    return {**off, "action_noise": noise}


def training_record(args: TrainArgs, model: Any, wall_s: float, sessions: list[str | None],
                    init: dict[str, Any] | None = None) -> dict[str, Any]:
    """What produced a run: the command that started it (``command``) and that of every session
    (``sessions``: the start, then each ``--resume``), seed, timesteps, wall time, the machine and
    the versions of Python, torch, stable-baselines3, numpy, gymnasium and this package, and the
    folder and model hash it started from (``init_from``)."""
    import os
    import platform

    import gymnasium
    import numpy as np
    import stable_baselines3
    import torch

    import agv_env

    return {"command": sessions[0], "sessions": sessions,
            "args": dataclasses.asdict(args), "seed": args.seed, "num_timesteps": int(model.num_timesteps),
            "wall_s": round(wall_s, 1), "resumed": len(sessions) > 1, "init_from": init,
            "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                        "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                        "python": platform.python_version(), "torch": torch.__version__,
                        "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__,
                        "gymnasium": gymnasium.__version__, "agv_env": agv_env.__version__},
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def main(ns: argparse.Namespace, argv: list[str] | None = None) -> int:
    import shlex

    command = None if argv is None else "agv " + shlex.join(argv)
    try:
        if ns.resume:
            run_dir = train(TrainArgs(), resume=ns.resume, command=command)
        else:
            run_dir = train(args_from_namespace(ns), command=command)
    except ValueError as exc:
        print(f"agv train: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("agv train: interrupted; resume with --resume", file=sys.stderr)
        return 130
    print(f"trained -> {run_dir}")
    return 0


