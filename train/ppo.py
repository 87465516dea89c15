"""PPO on the AGV envs (stable-baselines3), readable top to bottom.

    agv train --scenario random_road circle --total-timesteps 2000000 --seed 0
    agv train --config run.json            # a JSON file of the fields below replaces the flags
    agv train --resume runs/<run>          # continue an interrupted run from its last checkpoint
    agv train --scenario agv_env/Highway-v0 --n-envs 8 --batch-size 256   # a highway-env id

Every run writes ``<out>/<scenario>__<mode>__s<seed>__<time>/``: ``args.json``, ``tb/``
(TensorBoard), ``checkpoints/<timesteps>/`` (model with its optimizer, VecNormalize statistics,
timestep count and RNG states; a checkpoint counts once its ``state.json`` is written, and
``latest.json`` names the newest complete one), ``model.zip`` and ``vecnormalize.pkl`` at the end.
Every file is written atomically, so a run killed at any moment (Ctrl-C or SIGKILL) resumes from
its last checkpoint and loses at most one checkpoint interval.
"""

from __future__ import annotations

import argparse
import ast
import base64
import dataclasses
import inspect
import itertools
import json
import pickle
import random
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agv_env.files import atomic_path, write_json_atomic


@dataclass
class TrainArgs:
    scenario: list[str] = field(default_factory=lambda: ["random_road"])
    """scenario name(s); a list makes every reset draw one (never train on an evaluation scenario alone)"""
    action_mode: str = "voltage"
    """action mode of the env: voltage, setpoint or ideal"""
    randomize: bool = True
    """domain randomization of the vehicle at every reset (mass, yaw inertia, cornering stiffness)"""
    horizon: float = 20.0
    """episode length [s]"""
    env_options: dict[str, Any] = field(default_factory=dict)
    """more env keyword arguments (JSON on the command line), e.g. scenario_weights, scenario_options,
    initial_noise, reward_weights, params"""
    total_timesteps: int = 1_000_000
    """env steps to train for, all sub-envs together"""
    n_envs: int = 64
    """sub-envs of the batched SB3 VecEnv"""
    seed: int = 0
    """seed of everything: Python, numpy, torch and the envs"""
    learning_rate: float = 3e-4
    """Adam step size (at the start, with lr_schedule linear)"""
    lr_schedule: str = "linear"
    """constant, or linear: decays to 0 at total_timesteps (keeps the late updates from undoing the policy)"""
    n_steps: int = 128
    """steps per sub-env per rollout (a rollout is n_steps * n_envs transitions)"""
    batch_size: int = 2048
    """minibatch size of the PPO update"""
    n_epochs: int = 10
    """passes over each rollout"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_range: float = 0.2
    """PPO clipping parameter"""
    ent_coef: float = 0.0
    """entropy bonus coefficient"""
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    """hidden layers of the policy and value networks"""
    checkpoint_every: int = 100_000
    """checkpoint interval [env steps]; at most this much is lost on an interruption"""
    eval_every: int = 100_000
    """evaluation interval [env steps] on held-aside roads (seeds the training never uses)"""
    eval_episodes: int = 16
    """episodes per evaluation"""
    out: str = "runs"
    """folder the run folder is created in"""
    progress_bar: bool = True
    """show a progress bar (tqdm / rich)"""


LR_SCHEDULES = ("constant", "linear")


class LinearSchedule:
    """SB3 schedule: ``start`` times the progress remaining (1 at the start, 0 at the end)."""

    def __init__(self, start: float) -> None:
        self.start = start

    def __call__(self, progress_remaining: float) -> float:
        return self.start * progress_remaining


KEEP_CHECKPOINTS = 2  # the newest ones; older checkpoints are deleted
EVAL_SEED = 1_000_000  # held-aside roads: training sub-envs are seeded from seed .. seed + n_envs - 1


def _field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass (the ``--help`` of its flag)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, nxt in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr) \
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str):
            docs[node.target.id] = nxt.value.value
    return docs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per :class:`TrainArgs` field, its docstring the help; plus --config and --resume."""
    docs = _field_docs(TrainArgs)
    for f in dataclasses.fields(TrainArgs):
        flag = "--" + f.name.replace("_", "-")
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if isinstance(default, dict):
            parser.add_argument(flag, type=json.loads, default=None, help=f"{docs[f.name]} (default: {default})")
        elif isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=docs[f.name])
        elif isinstance(default, list):
            kind = type(default[0]) if default else str
            parser.add_argument(flag, nargs="+", type=kind, default=None, help=f"{docs[f.name]} (default: {default})")
        else:
            parser.add_argument(flag, type=type(default), default=None, help=f"{docs[f.name]} (default: {default})")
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
    from agv_env import ACTION_MODES, SCENARIO_NAMES

    if args.lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"unknown lr_schedule {args.lr_schedule!r}; valid choices: {', '.join(LR_SCHEDULES)}")
    if args.action_mode not in ACTION_MODES:
        raise ValueError(f"unknown action_mode {args.action_mode!r}; valid choices: {', '.join(ACTION_MODES)}")
    from agv_env import HIGHWAY_IDS

    for name in args.scenario:
        if name not in SCENARIO_NAMES and name not in HIGHWAY_IDS:
            raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIO_NAMES)} or one "
                             f"highway-env id: {', '.join(HIGHWAY_IDS)}")
    if highway_id(args) is None and any(name in HIGHWAY_IDS for name in args.scenario):
        raise ValueError(f"a highway-env id trains alone, not in a list: {args.scenario}")
    for name in ("total_timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every", "eval_every",
                 "eval_episodes"):
        if int(getattr(args, name)) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(args, name)}")
    if args.batch_size > args.n_steps * args.n_envs:
        raise ValueError(f"batch_size ({args.batch_size}) must be <= n_steps * n_envs ({args.n_steps * args.n_envs})")
    if not isinstance(args.env_options, dict):
        raise ValueError(f"env_options must be a JSON object of env keyword arguments, got {args.env_options!r}")
    taken = sorted(set(args.env_options) & set(OWN_ENV_KEYS))
    if taken:
        raise ValueError(f"env_options may not set {taken}: they have their own fields ({', '.join(OWN_ENV_KEYS)})")
    kwargs = env_kwargs(args)  # a bad key or value raises ValueError naming it
    if highway_id(args) is None:
        from agv_env import make_config

        make_config(kwargs)
    else:
        import gymnasium as gym

        gym.make(kwargs.pop("scenario"), **kwargs).close()


OWN_ENV_KEYS = ("scenario", "action_mode", "randomize", "horizon")


def env_kwargs(args: TrainArgs) -> dict[str, Any]:
    """The env keyword arguments of a run (training and evaluation envs alike)."""
    scenario: Any = args.scenario[0] if len(args.scenario) == 1 else list(args.scenario)
    return {"scenario": scenario, "action_mode": args.action_mode, "randomize": True if args.randomize else None,
            "horizon": args.horizon, **args.env_options}


def highway_id(args: TrainArgs) -> str | None:
    """The highway-env id a run trains on (its only scenario), or None."""
    from agv_env import HIGHWAY_IDS

    return args.scenario[0] if len(args.scenario) == 1 and args.scenario[0] in HIGHWAY_IDS else None


def run_vec_env(args: TrainArgs, n: int) -> Any:
    """The SB3 VecEnv of a run: the batched adapter over the core, or for a highway-env id SB3's
    DummyVecEnv of its single envs."""
    hid = highway_id(args)
    if hid is None:
        from agv_env.sb3 import TrackingVecEnv

        return TrackingVecEnv(n, full_info=False, **env_kwargs(args))
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    kwargs = env_kwargs(args)
    kwargs.pop("scenario")

    def one() -> Any:
        return gym.make(hid, **kwargs)

    return DummyVecEnv([one] * n)


def _env_rngs(venv: Any) -> list[np.random.Generator]:
    """The generators of the sub-envs of a run's (normalized) VecEnv."""
    inner = venv.venv
    if hasattr(inner, "_rngs"):
        return list(inner._rngs or [])
    return [e.unwrapped.np_random for e in inner.envs]


def run_name(args: TrainArgs) -> str:
    name = "+".join(s.replace("/", "-") for s in args.scenario)
    return f"{name}__{args.action_mode}__s{args.seed}__{time.strftime('%Y%m%d-%H%M%S')}"


# --- checkpoints ------------------------------------------------------------------------------
def _rng_state(venv: Any) -> dict[str, Any]:
    import torch

    return {"python": base64.b64encode(pickle.dumps(random.getstate())).decode(),
            # the legacy global state is what SB3's set_random_seed seeds, so it is what to keep
            "numpy": base64.b64encode(pickle.dumps(np.random.get_state())).decode(),  # noqa: NPY002
            "torch": base64.b64encode(torch.get_rng_state().numpy().tobytes()).decode(),
            "envs": [g.bit_generator.state for g in _env_rngs(venv)]}


def _restore_rng_state(state: dict[str, Any], venv: Any) -> None:
    import torch

    random.setstate(pickle.loads(base64.b64decode(state["python"])))
    np.random.set_state(pickle.loads(base64.b64decode(state["numpy"])))  # noqa: NPY002
    torch.set_rng_state(torch.from_numpy(np.frombuffer(base64.b64decode(state["torch"]), dtype=np.uint8).copy()))
    if state["envs"]:
        rngs = [np.random.default_rng() for _ in state["envs"]]
        for g, s in zip(rngs, state["envs"]):
            g.bit_generator.state = s
        inner = venv.venv
        if hasattr(inner, "_rngs"):
            inner._rngs = rngs
        else:
            for e, g in zip(inner.envs, rngs):
                e.unwrapped.np_random = g


def save_checkpoint(run_dir: Path, model: Any, wall_s: float = 0.0) -> Path:
    """Model (with its optimizer), VecNormalize statistics, timestep count, training wall time so
    far [s] and RNG states, each file written atomically; ``state.json`` last, then
    ``latest.json`` points at it."""
    steps = int(model.num_timesteps)
    folder = run_dir / "checkpoints" / f"{steps:012d}"
    folder.mkdir(parents=True, exist_ok=True)
    _save(folder, model)
    venv = model.get_env()
    write_json_atomic(folder / "state.json", {"num_timesteps": steps, "wall_s": wall_s, "rng": _rng_state(venv)})
    write_json_atomic(run_dir / "latest.json", {"checkpoint": folder.name, "num_timesteps": steps})
    for old in sorted((run_dir / "checkpoints").iterdir())[:-KEEP_CHECKPOINTS]:  # only after latest.json moved on
        shutil.rmtree(old, ignore_errors=True)
    return folder


def _save(folder: Path, model: Any) -> None:
    """``model.zip`` (policy and optimizer) and ``vecnormalize.pkl``, each written atomically."""
    with atomic_path(folder / "model.zip") as tmp:  # the temporary keeps the .zip suffix SB3 wants
        model.save(tmp)
    with atomic_path(folder / "vecnormalize.pkl") as tmp:
        model.get_env().save(str(tmp))


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run (None if it has none)."""
    try:
        name = json.loads((run_dir / "latest.json").read_text())["checkpoint"]
    except (OSError, ValueError, KeyError):
        return None
    folder = run_dir / "checkpoints" / name
    return folder if (folder / "state.json").exists() else None


def _callbacks(run_dir: Path, args: TrainArgs, eval_env: Any, clock: Any) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class Checkpoint(BaseCallback):  # type: ignore[misc]
        """At the start of a rollout (the update just done): a checkpoint every interval."""

        def __init__(self) -> None:
            super().__init__()
            self.last = -1
            self.learned = -1

        def _on_training_start(self) -> None:
            self.last = self.learned = int(self.model.num_timesteps)

        def _on_rollout_start(self) -> None:
            # the count of the steps the policy has learned from: a Ctrl-C mid-rollout saves this
            self.learned = int(self.model.num_timesteps)
            if self.model.num_timesteps - self.last >= args.checkpoint_every:
                save_checkpoint(run_dir, self.model, clock())
                self.last = int(self.model.num_timesteps)

        def _on_step(self) -> bool:
            return True

    class SameEpisodes(EvalCallback):  # type: ignore[misc]
        """Every evaluation on the same held-aside episodes (reseeded), so the curve compares
        policies, not draws of roads and initial errors."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(EVAL_SEED)
            return bool(super()._on_step())

    evaluate = SameEpisodes(eval_env, n_eval_episodes=args.eval_episodes,
                            eval_freq=max(1, args.eval_every // args.n_envs), log_path=str(run_dir / "eval"),
                            best_model_save_path=None, deterministic=True, verbose=0)
    return [Checkpoint(), evaluate]


# --- the run ----------------------------------------------------------------------------------
def train(args: TrainArgs, resume: str | Path | None = None, command: str | None = None) -> Path:
    """Train (or resume) a run; returns its folder.

    :param command: the command line that started it, recorded in ``training.json``
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    if resume is not None:
        run_dir = Path(resume)
        try:
            args = TrainArgs(**json.loads((run_dir / "args.json").read_text()))
        except (OSError, ValueError, TypeError) as exc:
            raise ValueError(f"{str(run_dir)!r} is not a run folder (no readable args.json): {exc}") from exc
        ckpt = latest_checkpoint(run_dir)
    else:
        validate(args)
        run_dir = Path(args.out) / run_name(args)
        run_dir.mkdir(parents=True, exist_ok=False)
        write_json_atomic(run_dir / "args.json", dataclasses.asdict(args))
        ckpt = None

    # --- seeding: everything random below draws from these ---------------------------------
    set_random_seed(args.seed)  # Python, numpy, torch
    venv = run_vec_env(args, args.n_envs)
    venv.seed(args.seed)
    eval_raw = run_vec_env(args, args.eval_episodes)
    eval_raw.seed(EVAL_SEED)
    # ------------------------------------------------------------------------------------------

    wall0 = 0.0
    if ckpt is None:
        env = VecNormalize(venv, gamma=args.gamma)
        lr = LinearSchedule(args.learning_rate) if args.lr_schedule == "linear" else args.learning_rate
        model = PPO("MlpPolicy", env, learning_rate=lr, n_steps=args.n_steps,
                    batch_size=args.batch_size, n_epochs=args.n_epochs, gamma=args.gamma, gae_lambda=args.gae_lambda,
                    clip_range=args.clip_range, ent_coef=args.ent_coef, seed=args.seed, device="cpu",
                    policy_kwargs={"net_arch": list(args.net_arch)}, tensorboard_log=str(run_dir / "tb"), verbose=0)
    else:
        env = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv)
        model = PPO.load(ckpt / "model.zip", env=env, device="cpu", tensorboard_log=str(run_dir / "tb"))
        state = json.loads((ckpt / "state.json").read_text())
        _restore_rng_state(state["rng"], env)
        wall0 = float(state.get("wall_s", 0.0))
    start = time.perf_counter()

    def clock() -> float:  # training wall time over every session of the run [s]
        return wall0 + time.perf_counter() - start

    eval_env = VecNormalize(VecMonitor(eval_raw), training=False, norm_reward=False, gamma=args.gamma)
    remaining = args.total_timesteps - int(model.num_timesteps)
    if remaining > 0:
        callbacks = _callbacks(run_dir, args, eval_env, clock)
        try:
            model.learn(remaining, callback=callbacks,
                        reset_num_timesteps=ckpt is None, tb_log_name="ppo", progress_bar=args.progress_bar)
        except KeyboardInterrupt:  # Ctrl-C: keep what was learned since the last checkpoint too
            # the rollout in progress is dropped: its steps were not learned from (the weights are
            # those of the last update), so the count goes back to where that rollout began
            if callbacks[0].learned >= 0:
                model.num_timesteps = callbacks[0].learned
            save_checkpoint(run_dir, model, clock())
            raise
    save_checkpoint(run_dir, model, clock())
    _save(run_dir, model)
    write_json_atomic(run_dir / "training.json", training_record(args, model, clock(), ckpt is not None, command))
    plot_curve(run_dir)
    return run_dir


def training_record(args: TrainArgs, model: Any, wall_s: float, resumed: bool, command: str | None) -> dict[str, Any]:
    """What produced a run: the command, seed, timesteps, wall time and the machine."""
    import os
    import platform

    import stable_baselines3
    import torch

    return {"command": command,
            "args": dataclasses.asdict(args), "seed": args.seed, "num_timesteps": int(model.num_timesteps),
            "wall_s": round(wall_s, 1), "resumed": resumed,
            "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                        "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                        "python": platform.python_version(), "torch": torch.__version__,
                        "stable_baselines3": stable_baselines3.__version__},
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def plot_curve(run_dir: Path) -> Path | None:
    """``curve.png``: the evaluation return and episode length on held-aside roads against
    timesteps (from the evaluation callback's ``eval/evaluations.npz``); None without matplotlib
    or evaluations."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    path = run_dir / "eval" / "evaluations.npz"
    if not path.is_file():
        return None
    data = np.load(path)
    steps, ret, length = data["timesteps"], data["results"], data["ep_lengths"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    ax1.plot(steps, ret.mean(axis=1), color="C0")
    ax1.fill_between(steps, ret.min(axis=1), ret.max(axis=1), color="C0", alpha=0.2)
    ax1.set_ylabel("evaluation return")
    ax1.set_title(f"PPO on held-aside episodes ({ret.shape[1]} per point: mean, min-max)", fontsize=9)
    ax2.plot(steps, length.mean(axis=1), color="C1")
    ax2.set_ylabel("episode length [steps]")
    ax2.set_xlabel("env steps")
    fig.tight_layout()
    out = run_dir / "curve.png"
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return out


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


# --- trained policies as predictors -------------------------------------------------------------
class TrainedPolicy:
    """A trained PPO policy with its observation normalization inside, behind the controllers'
    ``predict`` protocol: raw env observations in, actions out, so every rollout code treats it
    like STSMC (``agv_env.evaluation.rollout``, SB3's ``evaluate_policy``).

    :param model: the SB3 model
    :param normalization: the run's VecNormalize (its statistics; None: no normalization)
    :param action_mode: the action mode it was trained for
    """

    def __init__(self, model: Any, normalization: Any, action_mode: str) -> None:
        self.model = model
        self.normalization = normalization
        self.action_mode = action_mode

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """VecNormalize's own transform of raw observations.

        A policy trained on the core envs' 19 fields reads the first 19 of a longer observation
        (the highway ids' add ``gap`` and ``closing_speed`` after the same 19)."""
        obs = np.asarray(observation, dtype=np.float32)
        dim = int(self.model.observation_space.shape[0])
        if obs.shape[-1] > dim:
            obs = obs[..., :dim]
        elif obs.shape[-1] < dim:
            raise ValueError(f"this policy reads {dim} observation fields, got {obs.shape[-1]}")
        return obs if self.normalization is None else self.normalization.normalize_obs(obs)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions for single ``(19,)`` or batched ``(n, 19)`` raw observations (longer ones: see
        :meth:`normalize`)."""
        obs = np.asarray(observation)
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains non-finite values")
        return self.model.predict(self.normalize(obs), state=state, episode_start=episode_start,
                                  deterministic=deterministic)


def load_policy(path: str | Path) -> TrainedPolicy:
    """A :class:`TrainedPolicy` from a run folder (its final ``model.zip`` and
    ``vecnormalize.pkl``) or from a folder holding those two files. Loads on CPU, no network.
    Loading a model zip unpickles it: load only files you trust."""
    from stable_baselines3 import PPO

    folder = Path(path)
    model_path, stats_path = folder / "model.zip", folder / "vecnormalize.pkl"
    if not model_path.is_file():
        raise ValueError(f"no model.zip in {str(folder)!r} (a run folder or a folder with model.zip and "
                         "vecnormalize.pkl)")
    model = PPO.load(model_path, device="cpu")
    stats = None
    if stats_path.is_file():
        with open(stats_path, "rb") as fh:
            stats = pickle.load(fh)  # VecNormalize pickles itself without its venv
    mode = "voltage"
    args_file = folder / "args.json"
    if args_file.is_file():
        mode = json.loads(args_file.read_text()).get("action_mode", mode)
    return TrainedPolicy(model, stats, mode)


POLICIES_DIR = Path(__file__).parent / "policies"
SHIPPED_FILES = ("model.zip", "vecnormalize.pkl", "args.json", "training.json", "curve.png")


def default_policy_modes() -> tuple[str, ...]:
    """The action modes a default policy ships for."""
    return tuple(sorted(p.name for p in POLICIES_DIR.iterdir() if (p / "model.zip").is_file())) \
        if POLICIES_DIR.is_dir() else ()


def load_default_policy(action_mode: str = "voltage") -> TrainedPolicy:
    """The shipped PPO policy for ``action_mode`` (trained by ``agv train``; its command, seed,
    wall time, machine and learning curve lie beside it in ``train/policies/<mode>/``), as a
    predictor with the controllers' ``predict``. CPU only, no network.

    :param action_mode: ``"voltage"`` or ``"setpoint"``
    """
    modes = default_policy_modes()
    if action_mode not in modes:
        raise ValueError(f"no default policy for action_mode {action_mode!r}; shipped: {', '.join(modes) or 'none'}")
    return load_policy(POLICIES_DIR / action_mode)


def export_policy(run_dir: str | Path, dest: str | Path) -> Path:
    """Copy a finished run's :data:`SHIPPED_FILES` into ``dest`` (each atomically), e.g.
    ``train/policies/voltage`` to ship it as the default policy of its mode."""
    src, out = Path(run_dir), Path(dest)
    missing = [f for f in SHIPPED_FILES if not (src / f).is_file()]
    if missing:
        raise ValueError(f"{str(src)!r} is not a finished run: missing {', '.join(missing)}")
    out.mkdir(parents=True, exist_ok=True)
    for name in SHIPPED_FILES:
        with atomic_path(out / name) as tmp:
            shutil.copyfile(src / name, tmp)
    return out
