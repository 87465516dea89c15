"""Trained policies as predictors: an SB3 model with its observation normalization inside,
behind the controllers' ``predict`` protocol, loaded from a run folder or from the policies
shipped with the package (``train/policies/<algo>/<mode>/s<seed>/``: every training seed of
one recorded recipe), and ``agv export``.
"""

from __future__ import annotations

import contextlib
import json
import math
import pickle
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from agv_env.config import default_config
from agv_env.files import atomic_path
from agv_env.validation import choice

__all__ = ["ALGORITHMS", "DEFAULT_CONTROL_FREQUENCY", "INFERENCE_THREADS", "POLICIES_DIR", "SHIPPED_ALGOS",
           "SHIPPED_FILES", "TrainedPolicy", "default_policy_modes", "export_policy", "hold_steps",
           "inference_threads", "load_default_policies", "load_default_policy", "load_policy", "policy_dir",
           "policy_rate", "run_args", "saved_algorithm", "shipped_config", "shipped_seeds", "strip_optimizer_state",
           "training_scenarios"]


class TrainedPolicy:
    """A trained stable-baselines3 policy (PPO, SAC, TD3, ...) with its observation normalization
    inside, behind the controllers'
    ``predict`` protocol: raw env observations in, actions out, so every rollout code treats it
    like STSMC (``agv_env.evaluation.rollout``, SB3's ``evaluate_policy``).

    :param model: the SB3 model
    :param normalization: the run's VecNormalize (its statistics; None: no normalization)
    :param action_mode: the action mode it was trained for
    :param lowpass: the run's low-pass filtered fields (``obs_lowpass``: a
        :class:`train.lowpass.LowPass`), which :meth:`predict` appends to the raw observation as
        training did; it keeps one filter state per batch row, restarted where ``episode_start``
        is true (every row on the first call and when the batch size changes)
    :param fine: the run's fine-scale copies of fields (``obs_fine``: a :class:`train.fine.Fine`),
        appended after the filtered fields as training did
    :param symmetrize: act with the policy made left-right symmetric, (pi(o) + M_a pi(M_o o)) / 2
        with the reflections of :mod:`train.mirror` (the filtered fields reflected with their
        field, and so the fine copies): on a symmetric observation (a straight, on the path) it steers exactly 0, so the
        steady side offset a learned policy may hold is gone; a core id's policy only
    :param control_frequency: the policy rate it was trained at (the training env's
        ``control_frequency``) [Hz]; None: the env default
    :param env_frequency: the ``control_frequency`` of the env it will step [Hz], a whole multiple
        of ``control_frequency``; None: the same. At k times the rate :meth:`predict` decides on
        every k-th observation of each row (the first of an episode included) and holds that
        action for the k - 1 calls between, so the env receives what the training env applied (a
        zero-order hold of k env steps) and the filtered fields advance only on the observations
        training saw. :func:`agv_env.evaluation.rollout` refuses a policy built for another rate.
    """

    def __init__(self, model: Any, normalization: Any, action_mode: str, lowpass: Any = None,
                 symmetrize: bool = False, fine: Any = None, control_frequency: float | None = None,
                 env_frequency: float | None = None) -> None:
        self.control_frequency = DEFAULT_CONTROL_FREQUENCY if control_frequency is None else float(control_frequency)
        self.env_frequency = self.control_frequency if env_frequency is None else float(env_frequency)
        #: env steps per decision
        self.hold = hold_steps(self.control_frequency, self.env_frequency)
        self._held: np.ndarray | None = None  # (n, 2) the actions held, one row per batch row
        self._age: np.ndarray | None = None  # (n,) env steps since each row's last decision
        self.model = model
        self.normalization = normalization
        self.action_mode = action_mode
        self.lowpass = lowpass
        self.fine = fine
        # the observation transforms of the run, in training's order (train/lowpass.py, train/fine.py)
        self.appended = [f for f in (lowpass, fine) if f is not None]
        self.reflection: np.ndarray | None = None  # with symmetrize: the observation's signs, appended fields too
        if symmetrize:
            from train.mirror import OBS_MIRROR

            signs = np.concatenate([OBS_MIRROR, *(OBS_MIRROR[f.index] for f in self.appended)])
            dim = int(model.observation_space.shape[0])
            if dim != len(signs):
                raise ValueError(f"symmetrize reflects a core id's {len(OBS_MIRROR)} observation fields (and their "
                                 f"filtered and fine copies: {len(signs)} in all); this policy reads {dim}")
            self.reflection = signs

    @property
    def symmetrize(self) -> bool:
        """Whether the policy acts symmetrized (``symmetrize`` at construction)."""
        return self.reflection is not None

    def normalize(self, observation: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """VecNormalize's own transform of raw observations, after the low-pass filter (if the
        run has one) is advanced by them and the fine copies (if any) are appended.

        A policy trained on the core envs' 19 fields reads the first 19 of a longer observation
        (the highway ids' add ``gap`` and ``closing_speed`` after the same 19)."""
        return self._scale(self._filtered(observation, episode_start))

    def _filtered(self, observation: np.ndarray, episode_start: np.ndarray | None) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        dim = int(self.model.observation_space.shape[0]) - sum(f.size for f in self.appended)
        if obs.shape[-1] > dim:
            obs = obs[..., :dim]
        elif obs.shape[-1] < dim:
            hint = "" if self.appended else (" (a run trained with obs_lowpass or obs_fine needs its args.json "
                                             "beside model.zip, which says the fields it appends)")
            raise ValueError(f"this policy reads {dim} observation fields, got {obs.shape[-1]}{hint}")
        if self.appended:
            batch = obs.reshape(-1, dim)
            for fields in self.appended:
                batch = fields(batch, episode_start)
            obs = batch.reshape(*obs.shape[:-1], -1)
        return obs

    def _scale(self, obs: np.ndarray) -> np.ndarray:
        return obs if self.normalization is None else self.normalization.normalize_obs(obs)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions for single ``(19,)`` or batched ``(n, 19)`` raw observations (longer ones: see
        :meth:`normalize`); with ``symmetrize``, the mean of the policy's action and the reflected
        action on the reflected observation, both drawn as ``deterministic`` says; in an env
        faster than the policy rate, held between decisions (``env_frequency``)."""
        obs = np.asarray(observation)
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains non-finite values")
        if self.hold == 1:
            return self._decide(obs, state, episode_start, deterministic)
        batch = obs.reshape(-1, obs.shape[-1])
        n = len(batch)
        if self._age is None or len(self._age) != n:  # a new batch: every row begins
            start, age = np.ones(n, dtype=bool), np.zeros(n, dtype=np.int64)
        else:
            start = np.zeros(n, dtype=bool) if episode_start is None else np.asarray(episode_start, bool).reshape(n)
            age = np.where(start, 0, self._age)
        due = age % self.hold == 0
        if due.all():
            self._held = np.array(self._decide(batch, state, start, deterministic)[0])
        elif due.any() and self._held is not None:  # rows that hold keep their action and their filters' state
            memory = [getattr(f, "memory", None) for f in self.appended]  # the low-pass filters' (n, k) state
            act, _ = self._decide(batch, state, start, deterministic)
            for f, m in zip(self.appended, memory):
                if m is not None:
                    f.memory = np.where(due[:, None], f.memory, m)
            self._held = np.where(due[:, None], act, self._held)
        self._age = age + 1
        out = np.array(self._held)  # never None here: a new batch decides every row
        return (out[0] if obs.ndim == 1 else out), state

    def _decide(self, obs: np.ndarray, state: Any, episode_start: np.ndarray | None,
                deterministic: bool) -> tuple[np.ndarray, Any]:
        if self.reflection is None:
            return self.model.predict(self.normalize(obs, episode_start), state=state, episode_start=episode_start,
                                      deterministic=deterministic)
        from train.mirror import ACTION_MIRROR

        # one filter state: the filter is linear and tanh odd, so the reflected observation's appended fields are
        # the reflected ones
        seen = self._filtered(obs, episode_start)
        batch = seen.reshape(-1, seen.shape[-1])
        act, _ = self.model.predict(self._scale(np.concatenate([batch, batch * self.reflection])),
                                    deterministic=deterministic)
        n = len(batch)
        out = ((act[:n] + act[n:] * ACTION_MIRROR) / 2).astype(act.dtype)
        return (out[0] if obs.ndim == 1 else out), state


#: the envs' default policy rate [Hz]: what ``agv bench`` and ``agv play`` step, and what the shipped policies load for
DEFAULT_CONTROL_FREQUENCY = float(default_config()["control_frequency"])

#: torch's intra-op threads while ``agv bench`` runs its policies (:func:`inference_threads`)
INFERENCE_THREADS = 1


@contextlib.contextmanager
def inference_threads(threads: int = INFERENCE_THREADS) -> Iterator[int]:
    """torch's intra-op threads set to ``threads`` inside the block, restored after; yields the
    number set. A policy acting on a few dozen observations does too little work per call to
    share it between threads: here one thread steps a shipped policy's ``predict`` in about 0.6 x
    the time of two, and many times faster while other processes load the cores (the threads
    then wait on each other).

    :param threads: the intra-op thread count, >= 1
    """
    import torch

    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield threads
    finally:
        torch.set_num_threads(before)


#: stable-baselines3's algorithms by the package of their policy class, as a saved model records it
ALGORITHMS = ("ppo", "sac", "td3", "a2c", "ddpg", "dqn")


def run_args(folder: str | Path) -> dict[str, Any]:
    """A run folder's ``args.json`` (the ``agv train`` fields it ran with), {} if it has none."""
    path = Path(folder) / "args.json"
    return dict(json.loads(path.read_text())) if path.is_file() else {}


def saved_algorithm(model_path: Path) -> str:
    """The algorithm of a saved SB3 model (``ppo``, ``sac``...), from the module of the policy
    class its ``data`` records; no unpickling."""
    import zipfile

    try:
        with zipfile.ZipFile(model_path) as z:
            data = json.loads(z.read("data"))
        module = str(data["policy_class"]["__module__"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{str(model_path)!r} is not a saved stable-baselines3 model: {exc}") from exc
    for name in ALGORITHMS:
        if module.startswith(f"stable_baselines3.{name}."):
            return name
    if module.startswith("stable_baselines3.common.policies"):  # PPO and A2C share ActorCriticPolicy
        return "ppo"
    raise ValueError(f"{str(model_path)!r}: a policy of {module!r}, not one of stable-baselines3's "
                     f"{', '.join(ALGORITHMS)}")


def load_policy(path: str | Path, normalized: bool = True, model_file: str = "model.zip",
                default_mode: str = "voltage", symmetrize: bool | None = None,
                env_frequency: float | None = None) -> TrainedPolicy:
    """A :class:`TrainedPolicy` from a run folder (its final ``model.zip`` and
    ``vecnormalize.pkl``) or from a folder holding those two files; the algorithm (PPO, SAC, TD3,
    ...) is the one the model was saved by. Loads on CPU, no network. Loading a model zip
    unpickles it: load only files you trust.

    :param normalized: the policy was trained on normalized observations (every ``agv train``
        run is), so ``vecnormalize.pkl`` must be there; ``False`` loads a model trained on raw
        observations and ignores any statistics
    :param model_file: the model's file name in the folder
    :param default_mode: the action mode when the folder has no ``args.json`` that says it
    :param symmetrize: act symmetrized left for right (:class:`TrainedPolicy`); None: as the
        run's ``args.json`` says (``symmetrize``, off if it does not say)
    :param env_frequency: the ``control_frequency`` of the env it will step [Hz] (:class:`TrainedPolicy`);
        None: the rate it was trained at, as the run's ``args.json`` says (the env default if it does not say)
    :raises ValueError: no model, ``normalized`` and no ``vecnormalize.pkl``, or an ``env_frequency``
        that is not a whole multiple of the training rate
    """
    import stable_baselines3

    folder = Path(path)
    model_path, stats_path = folder / model_file, folder / "vecnormalize.pkl"
    if not model_path.is_file():
        raise ValueError(f"no {model_file} in {str(folder)!r} (a run folder or a folder with {model_file} and "
                         "vecnormalize.pkl)")
    if normalized and not stats_path.is_file():
        raise ValueError(f"no vecnormalize.pkl in {str(folder)!r}: the policy was trained on normalized observations "
                         "and acts wrongly on raw ones; copy the run's vecnormalize.pkl beside model.zip, or pass "
                         "normalized=False for a model trained without VecNormalize")
    algorithm = getattr(stable_baselines3, saved_algorithm(model_path).upper())
    # the learning-rate schedule is pickled by its module path, which a predictor never calls: a
    # placeholder keeps models loadable across renames of the training code
    model = algorithm.load(model_path, device="cpu", custom_objects={"learning_rate": 0.0, "lr_schedule": _no_rate})
    stats = None
    if normalized:
        with open(stats_path, "rb") as fh:
            stats = pickle.load(fh)  # VecNormalize pickles itself without its venv
    recorded = run_args(folder)
    rate = policy_rate(recorded.get("env_options"))
    lowpass = None
    if recorded.get("obs_lowpass"):
        from train.lowpass import LowPass

        lowpass = LowPass(recorded["obs_lowpass"], rate)
    fine = None
    if recorded.get("obs_fine"):
        from train.fine import Fine

        fine = Fine(recorded["obs_fine"])
    symmetric = bool(recorded.get("symmetrize", False)) if symmetrize is None else symmetrize
    return TrainedPolicy(model, stats, recorded.get("action_mode", default_mode), lowpass, symmetric, fine,
                         control_frequency=rate, env_frequency=env_frequency)


def policy_rate(env_options: dict[str, Any] | None) -> float:
    """A run's policy rate [Hz] from its ``env_options`` (``args.json`` or a config): their
    ``control_frequency``, else the envs' default."""
    return float((env_options or {}).get("control_frequency", DEFAULT_CONTROL_FREQUENCY))


def hold_steps(policy_rate: float, env_rate: float) -> int:
    """Env steps per decision of a policy trained at ``policy_rate`` in an env stepping at
    ``env_rate`` [Hz]: their ratio, which must be a whole number >= 1.

    >>> hold_steps(25.0, 100.0)
    4
    >>> hold_steps(25.0, 60.0)
    Traceback (most recent call last):
    ValueError: env_frequency 60.0 Hz is not a whole multiple of the policy's rate 25.0 Hz; valid: 25, 50, 75, ... Hz
    """
    for name, rate in (("control_frequency", policy_rate), ("env_frequency", env_rate)):
        if isinstance(rate, bool) or not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"{name} must be a finite rate > 0 [Hz], got {rate!r}")
    ratio = env_rate / policy_rate
    k = round(ratio)
    if k < 1 or abs(ratio - k) > 1e-9 * ratio:
        valid = ", ".join(f"{j * policy_rate:g}" for j in (1, 2, 3))
        raise ValueError(f"env_frequency {env_rate} Hz is not a whole multiple of the policy's rate {policy_rate} Hz; "
                         f"valid: {valid}, ... Hz")
    return int(k)


def _no_rate(_: float) -> float:
    return 0.0


POLICIES_DIR = Path(__file__).parent / "policies"
SHIPPED_FILES = ("model.zip", "vecnormalize.pkl", "args.json", "training.json", "curve.png")
#: the learned algorithms a policy may ship for (``train/policies/<algo>/<mode>/s<seed>/``)
SHIPPED_ALGOS = ("ppo", "sac", "td3")


def policy_dir(algo: str, action_mode: str, seed: int) -> Path:
    """The folder of one shipped policy: ``train/policies/<algo>/<action_mode>/s<seed>``."""
    return POLICIES_DIR / algo / action_mode / f"s{seed}"


def shipped_seeds(algo: str = "ppo", action_mode: str = "voltage") -> tuple[int, ...]:
    """The training seeds shipped for ``algo`` in ``action_mode`` (every seed of its recipe), sorted."""
    folder = POLICIES_DIR / algo / action_mode
    if not folder.is_dir():
        return ()
    return tuple(sorted(int(p.name[1:]) for p in folder.iterdir()
                        if p.name[:1] == "s" and p.name[1:].isdigit() and (p / "model.zip").is_file()))


def shipped_config(algo: str = "ppo", action_mode: str = "voltage") -> Path:
    """The config file of ``algo``'s shipped recipe in ``action_mode``: the ``train/configs/``
    file that its shipped seeds' recorded command names (seed 0's; one recipe for all seeds).

    :raises ValueError: nothing shipped there, or a command that names no config of the package
    """
    import shlex

    seeds = _check_shipped(algo, action_mode)
    record = json.loads((policy_dir(algo, action_mode, seeds[0]) / "training.json").read_text())
    argv = shlex.split(record["command"])
    name = argv[argv.index("--config") + 1] if "--config" in argv else ""
    path = POLICIES_DIR.parents[1] / name  # the command names it from the repo's root (or site-packages')
    if not name.startswith("train/configs/") or not path.is_file():
        raise ValueError(f"the shipped {algo} {action_mode} policies' command names no config of train/configs/: "
                         f"{record['command']!r}")
    return path


def default_policy_modes(algo: str = "ppo") -> tuple[str, ...]:
    """The action modes ``algo`` ships policies for."""
    folder = POLICIES_DIR / algo
    return tuple(sorted(p.name for p in folder.iterdir() if shipped_seeds(algo, p.name))) if folder.is_dir() else ()


def _check_shipped(algo: str, action_mode: str) -> tuple[int, ...]:
    choice("algo", algo, SHIPPED_ALGOS)
    seeds = shipped_seeds(algo, action_mode)
    if not seeds:
        modes = default_policy_modes(algo)
        raise ValueError(f"no default {algo} policy for action_mode {action_mode!r}; "
                         f"shipped: {', '.join(modes) or 'none'}")
    return seeds


def load_default_policy(action_mode: str = "voltage", algo: str = "ppo", seed: int = 0,
                        env_frequency: float | None = None) -> TrainedPolicy:
    """One shipped policy: training seed ``seed`` of ``algo``'s recipe in ``action_mode`` (trained
    by ``agv train``; its command, wall time, machine and learning curve lie beside it in
    ``train/policies/<algo>/<mode>/s<seed>/``), as a predictor with the controllers' ``predict``.
    CPU only, no network. One seed is an anecdote: :func:`load_default_policies` gives them all.

    :param action_mode: ``"voltage"`` or ``"setpoint"``
    :param algo: ``"ppo"``, ``"sac"`` or ``"td3"``
    :param seed: a training seed of :func:`shipped_seeds`
    :param env_frequency: the ``control_frequency`` of the env it will step [Hz]; None: the env
        default, whatever rate the recipe trained at (:class:`TrainedPolicy`)
    """
    seeds = _check_shipped(algo, action_mode)
    if seed not in seeds:
        raise ValueError(f"no {algo} {action_mode} policy of training seed {seed!r}; shipped seeds: "
                         f"{', '.join(map(str, seeds))}")
    return load_policy(policy_dir(algo, action_mode, seed), env_frequency=_default_rate(env_frequency))


def load_default_policies(action_mode: str = "voltage", algo: str = "ppo",
                          env_frequency: float | None = None) -> dict[int, TrainedPolicy]:
    """Every shipped training seed of ``algo``'s recipe in ``action_mode``: {seed: predictor}
    (``env_frequency`` as in :func:`load_default_policy`)."""
    rate = _default_rate(env_frequency)
    return {seed: load_policy(policy_dir(algo, action_mode, seed), env_frequency=rate)
            for seed in _check_shipped(algo, action_mode)}


def _default_rate(env_frequency: float | None) -> float:
    return DEFAULT_CONTROL_FREQUENCY if env_frequency is None else env_frequency


def training_scenarios(policy_folder: str | Path) -> tuple[str, ...]:
    """The scenarios a run trained on (its ``args.json``), () if it does not say."""
    return tuple(run_args(policy_folder).get("scenario", ()))


def export_policy(run_dir: str | Path, dest: str | Path, symmetrize: bool | None = None) -> Path:
    """Copy a finished run's :data:`SHIPPED_FILES` into ``dest`` (each atomically), e.g.
    ``train/policies/ppo/voltage/s3`` to ship it as training seed 3 of its recipe.

    ``model.zip`` is copied without its optimizers' moments (:func:`strip_optimizer_state`):
    they are half of a SAC or TD3 model's size and no use for acting; the weights are unchanged,
    and a run resumes from its own checkpoints, not from an exported policy.

    :param symmetrize: set the copy's ``args.json`` ``symmetrize`` (the policy then acts
        symmetrized, :class:`TrainedPolicy`; the training it records is unchanged, as the field
        changes nothing in training); None copies it as it is
    :raises ValueError: not a finished run, or ``symmetrize`` for a policy it cannot reflect
    """
    src, out = Path(run_dir), Path(dest)
    missing = [f for f in SHIPPED_FILES if not (src / f).is_file()]
    if missing:
        raise ValueError(f"{str(src)!r} is not a finished run: missing {', '.join(missing)}")
    args = run_args(src)
    if symmetrize is not None:
        if symmetrize:
            load_policy(src, symmetrize=True)  # refuses a policy it cannot reflect, before anything is written
        args["symmetrize"] = bool(symmetrize)
    out.mkdir(parents=True, exist_ok=True)
    for name in SHIPPED_FILES:
        with atomic_path(out / name) as tmp:
            if name == "model.zip":
                strip_optimizer_state(src / name, tmp)
            elif name == "args.json" and symmetrize is not None:
                tmp.write_text(json.dumps(args, indent=1))
            else:
                shutil.copyfile(src / name, tmp)
    return out


def strip_optimizer_state(src: str | Path, dest: str | Path) -> None:
    """Write the SB3 model zip ``src`` to ``dest`` with every optimizer's per-parameter state
    (Adam's moments and step counts) emptied; every other member is copied byte for byte. SB3
    loads the result as it loads the original (the optimizers start afresh if trained on)."""
    import io
    import zipfile

    import torch

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename.endswith("optimizer.pth"):
                state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
                buf = io.BytesIO()
                torch.save({"state": {}, "param_groups": state["param_groups"]}, buf)
                data = buf.getvalue()
            zout.writestr(item, data)
