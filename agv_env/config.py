"""An env's configuration: every keyword argument with its default and unit
(:func:`default_config`), and the one place they are validated and frozen into an
:class:`EnvConfig` (:func:`make_config`). The core, the envs and the SB3 adapter read it; none
writes into it.

>>> cfg = make_config({"scenario": "circle", "horizon": 5})
>>> cfg.horizon, cfg["action_mode"], cfg.params.mass
(5.0, 'voltage', 1573.0)
>>> make_config({"horizon": 0})
Traceback (most recent call last):
ValueError: horizon must be a finite number > 0, got 0
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from agv_env import layout as L
from agv_env.params import VehicleParams, resolve_params
from agv_env.references import SCENARIOS, scenario_options
from agv_env.roads import road_options
from agv_env.validation import choice, finite, integer, nonnegative, positive

__all__ = ["ACTION_MODES", "DEFAULT_RANDOMIZE", "INITIAL_NOISE_KEYS", "ROAD", "ROAD_CORRIDOR", "SCENARIO_NAMES",
           "TYRE_MODELS", "EnvConfig", "default_config", "make_config", "scaled_ranges"]

ROAD = "random_road"
#: every scenario name: the fixed ones of agv_env.references and the procedural roads
SCENARIO_NAMES: tuple[str, ...] = (*SCENARIOS, ROAD)
ROAD_CORRIDOR = 4.0  # default max_lateral_error of random roads [m]

ACTION_MODES = {"voltage": L.MODE_VOLTAGE, "setpoint": L.MODE_SETPOINT, "ideal": L.MODE_IDEAL}
TYRE_MODELS = {"atan": L.TYRE_ATAN, "linear": L.TYRE_LINEAR, "saturated": L.TYRE_SATURATED}

# Ranges for ``randomize=True``: multipliers of the nominal value.
DEFAULT_RANDOMIZE: dict[str, tuple[float, float]] = {
    "mass": (0.9, 1.1),
    "yaw_inertia": (0.9, 1.1),
    "cornering_stiffness_front": (0.5, 1.0),
    "cornering_stiffness_rear": (0.5, 1.0),
}
INITIAL_NOISE_KEYS = ("lateral", "heading", "speed")


def default_config() -> dict[str, Any]:
    """Every configuration key, with its unit. Keyword arguments of the envs override these."""
    return {
        "scenario": "sine_heading",  # a name of SCENARIO_NAMES, or a list of them (each reset draws one)
        "scenario_weights": None,  # None (uniform) | one weight >= 0 per listed scenario
        "action_mode": "voltage",  # voltage | setpoint | ideal
        "tyre_model": "atan",  # atan | linear | saturated
        "params": "thesis",  # preset name or VehicleParams, or a list of them: one per sub-env
        "control_frequency": 100.0,  # policy rate [Hz]
        "physics_frequency": 200.0,  # simulation rate [Hz], rounded up to a multiple of the above
        "horizon": 20.0,  # episode length before truncation [s]
        "max_episode_steps": None,  # None | steps: episodes end at the earlier of this and horizon
        "max_lateral_error": None,  # corridor half-width: terminate beyond it [m]; None: the scenario's (4 m,
        #                             25 m for the heading step)
        "max_heading_error": math.pi / 2,  # loss of control beyond this |heading error| [rad]; None: never
        "max_slip_angle": 0.6,  # loss of control beyond this |body slip angle| atan(vy / vx) [rad], judged
        #                        above 1 m/s; None: never
        "min_speed_ratio": None,  # stall below this x the reference speed [-], in (0, 1); None: never
        #                          (judged from the first step, so for starts near the reference speed)
        "randomize": None,  # None | True | {VehicleParams field: (low, high) absolute}
        "obs_noise": None,  # None | std for every field | {obs field: std}, in the field's unit
        "initial_noise": {"lateral": 0.1, "heading": 0.02, "speed": 0.5},  # uniform +- [m, rad, m/s]
        "preview_times": (0.0, 0.25, 0.5, 0.75, 1.0),  # curvature preview ahead [s]
        "reward_weights": {  # reward = sum of the named terms, each weight * a term in [-1, 0] (alive: +1)
            "lateral": 0.6,  # * -min(1, |lateral error| / 2 m)^2
            "heading": 0.1,  # * -(heading error / pi rad)^2
            "speed": 0.1,  # * -min(1, |speed error| / 5 m/s)^2
            "effort": 0.01,  # * -|action|^2 / 2 (normalized action)
            "rate": 0.1,  # * -|action - previous action|_1 / 4: the total variation of the action
            "alive": 1.0,  # * 1 per step not terminated; above the other weights' sum, so a step on
            #                the path is always worth more than leaving the corridor
        },
        "reward_scales": {  # the error at which a tracking term reaches its weight (and stays there)
            "lateral": L.REWARD_LATERAL_SCALE,  # [m]
            "heading": L.REWARD_HEADING_SCALE,  # [rad]
            "speed": L.REWARD_SPEED_SCALE,  # [m/s]
        },
        "reward_shapes": {"lateral": "squared", "heading": "squared", "speed": "squared"},  # or "absolute":
        #                 the term is its capped error ratio itself, not squared, or "sqrt": its root
        "scenario_options": {},  # options of the scenario (also plain keywords); for a list {name: {options}}
    }


@dataclasses.dataclass(frozen=True, eq=False)
class EnvConfig(Mapping[str, Any]):
    """An env's configuration: every key of :func:`default_config`, validated and normalized
    (units there), plus what :func:`make_config` derives from them. Immutable; built only by
    :func:`make_config`. It reads like a dict too (``config["horizon"]``), which is how the keys
    an env adds to :func:`default_config` (``extras``, e.g. the highway ids' ``speed``) are read.
    """

    scenario: str | tuple[str, ...]
    scenario_weights: np.ndarray  #: probabilities, one per scenario of ``scenarios``
    action_mode: str
    tyre_model: str
    params: VehicleParams  #: the (first) vehicle
    control_frequency: float  #: [Hz]
    physics_frequency: float  #: [Hz]
    horizon: float  #: [s]
    max_episode_steps: int | None
    max_lateral_error: float | None  #: as given [m]; the core's ``max_lateral_error`` is the one in force
    max_heading_error: float | None  #: [rad]; None: no limit
    max_slip_angle: float | None  #: [rad]; None: no limit
    min_speed_ratio: float | None  #: [-]; None: no stall limit
    randomize: dict[str, tuple[float, float]] | None  #: absolute (low, high) per VehicleParams field
    obs_noise: np.ndarray | None  #: std per observation field
    initial_noise: dict[str, float]  #: uniform +- [m, rad, m/s]
    preview_times: tuple[float, ...]  #: [s]
    reward_weights: dict[str, float]
    reward_scales: dict[str, float]  #: [m, rad, m/s]
    reward_shapes: dict[str, str]  #: "squared", "absolute" or "sqrt" per tracking term
    scenario_options: dict[str, Any]  #: as given
    # derived
    scenarios: tuple[str, ...] = ()  #: the scenario names (one, or the list)
    options_by_scenario: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    params_per_env: tuple[VehicleParams, ...] | None = None  #: one vehicle per sub-env, if a list was given
    external: bool = False  #: each vehicle's path comes from the env (TrackingCore.load_path)
    extras: dict[str, Any] = dataclasses.field(default_factory=dict)  #: keys an env adds (validated by it)

    def __getitem__(self, key: str) -> Any:
        if key in _CONFIG_FIELDS:
            return getattr(self, key)
        if key in self.extras:
            return self.extras[key]
        raise KeyError(key)

    def __iter__(self) -> Iterator[str]:
        yield from _CONFIG_FIELDS
        yield from self.extras

    def __len__(self) -> int:
        return len(_CONFIG_FIELDS) + len(self.extras)


_CONFIG_FIELDS = tuple(f.name for f in dataclasses.fields(EnvConfig) if f.name != "extras")


def make_config(kwargs: Mapping[str, Any], external: str | None = None,
                defaults: Mapping[str, Any] | None = None,
                validate_extras: Callable[[dict[str, Any]], None] | None = None) -> EnvConfig:
    """Merge keyword arguments into :func:`default_config`, validating every key and value: the
    one place an :class:`EnvConfig` is built.

    Keywords that are neither config keys nor options of the chosen scenario raise ValueError
    naming the valid choices.

    :param external: for envs that give each vehicle its path themselves (the highway-env
        scenarios, through :meth:`TrackingCore.load_path`): the name of that scenario. ``scenario``
        is then fixed and not a keyword.
    :param defaults: the keys (with defaults) an env adds to :func:`default_config`, or whose
        defaults it changes
    :param validate_extras: the env's check of the whole merged config, as a dict it may
        normalize in place (its added keys, and how they relate to the others), before it is frozen
    """
    cfg = default_config()
    if defaults:
        cfg.update(defaults)
    if "config" in kwargs:
        raise ValueError("pass configuration keys as keyword arguments, not config=")
    if external is not None:
        if "scenario" in kwargs or "scenario_weights" in kwargs or "scenario_options" in kwargs:
            raise ValueError(f"this env's scenario is {external!r} (its path comes from the road); scenario, "
                             "scenario_weights and scenario_options are not keywords of it")
        cfg["scenario"] = external
    scenario = kwargs.get("scenario", cfg["scenario"])
    names = (external,) if external is not None else _scenario_names(scenario)
    single = isinstance(scenario, str)
    valid_opts = () if external is not None else _options_of(names[0]) if single else ()
    scen_opts: dict[str, Any] = {}
    for key, value in kwargs.items():
        if key == "scenario_options":
            if not isinstance(value, Mapping):
                raise ValueError(f"scenario_options must be a dict, got {type(value).__name__}")
            scen_opts.update(dict(value))
        elif key in cfg:
            cfg[key] = value
        elif key in valid_opts:
            scen_opts[key] = value
        else:
            hint = ("" if external is not None else
                    f"; options of scenario {scenario!r}: {', '.join(valid_opts) or '(none)'}" if single else
                    "; with a scenario list give options per name: scenario_options={name: {option: value}}")
            hidden = ("scenario_options",) if external is None else ("scenario_options", "scenario", "scenario_weights")
            raise ValueError(f"unknown keyword {key!r}; valid keywords: "
                             f"{', '.join(k for k in cfg if k not in hidden)}{hint}")
    if single:
        by_name = {names[0]: scen_opts}
    else:
        unknown = sorted(set(scen_opts) - set(names))
        if unknown:
            raise ValueError(f"scenario_options for a list is {{name: {{options}}}}; {', '.join(map(repr, unknown))} "
                             f"is not a listed scenario ({', '.join(names)})")
        by_name = {}
        for name in names:
            opts = scen_opts.get(name, {})
            if not isinstance(opts, Mapping):
                raise ValueError(f"scenario_options[{name!r}] must be a dict of options, got {opts!r}")
            by_name[name] = dict(opts)
    cfg["scenario_options"] = scen_opts
    cfg["external"] = external is not None
    cfg["scenarios"] = names
    cfg["options_by_scenario"] = by_name
    cfg["scenario_weights"] = _weights(cfg["scenario_weights"], names)
    choice("action_mode", cfg["action_mode"], ACTION_MODES)
    choice("tyre_model", cfg["tyre_model"], TYRE_MODELS)
    if isinstance(cfg["params"], (list, tuple)):  # one vehicle per sub-env
        if not cfg["params"]:
            raise ValueError("params as a list needs one preset name or VehicleParams per sub-env, got []")
        cfg["params_per_env"] = tuple(resolve_params(p) for p in cfg["params"])
        cfg["params"] = cfg["params_per_env"][0]
    else:
        cfg["params"] = resolve_params(cfg["params"])
        cfg["params_per_env"] = None
    for key in ("control_frequency", "physics_frequency", "horizon", "max_lateral_error"):
        if not (key == "max_lateral_error" and cfg[key] is None):
            cfg[key] = positive(key, cfg[key])
    if cfg["max_heading_error"] is not None:
        cfg["max_heading_error"] = positive("max_heading_error", cfg["max_heading_error"])
    if cfg["min_speed_ratio"] is not None:
        ratio = finite("min_speed_ratio", cfg["min_speed_ratio"])
        if not 0.0 < ratio < 1.0:
            raise ValueError("min_speed_ratio must lie in (0, 1) (a fraction of the reference speed) or be None "
                             f"for no stall limit, got {cfg['min_speed_ratio']!r}")
        cfg["min_speed_ratio"] = ratio
    if cfg["max_slip_angle"] is not None:
        cfg["max_slip_angle"] = positive("max_slip_angle", cfg["max_slip_angle"])
        if cfg["max_slip_angle"] >= math.pi / 2:
            raise ValueError("max_slip_angle must be below pi/2 rad (or None for no limit), "
                             f"got {cfg['max_slip_angle']!r}")
    if cfg["max_episode_steps"] is not None:
        cfg["max_episode_steps"] = integer("max_episode_steps", cfg["max_episode_steps"], 1)
    cfg["reward_weights"] = _per_term(cfg, "reward_weights", "weight", finite)
    cfg["reward_scales"] = _per_term(cfg, "reward_scales", "scale > 0", positive)
    cfg["reward_shapes"] = _per_term(cfg, "reward_shapes", "shape", lambda name, v: choice(name, v, L.REWARD_SHAPES))
    noise = dict(default_config()["initial_noise"])
    given = cfg["initial_noise"]
    if isinstance(given, (int, float)) and not isinstance(given, bool):
        given = {k: given for k in INITIAL_NOISE_KEYS}
    for key, value in dict(given or {k: 0.0 for k in INITIAL_NOISE_KEYS}).items():
        if key not in noise:
            raise ValueError(f"unknown initial_noise key {key!r}; valid keys: {', '.join(INITIAL_NOISE_KEYS)}")
        noise[key] = nonnegative(f"initial_noise[{key!r}]", value)
    cfg["initial_noise"] = noise
    prev = tuple(float(v) for v in cfg["preview_times"])
    if len(prev) != L.N_PREVIEW or not all(math.isfinite(v) and v >= 0 for v in prev):
        raise ValueError(f"preview_times must be {L.N_PREVIEW} finite times >= 0 s, got {cfg['preview_times']!r}")
    cfg["preview_times"] = prev
    cfg["randomize"] = _randomize_ranges(cfg["randomize"], cfg["params"])
    cfg["obs_noise"] = _obs_noise(cfg["obs_noise"])
    if validate_extras is not None:
        validate_extras(cfg)
    own = {k: cfg.pop(k) for k in _CONFIG_FIELDS}
    return EnvConfig(**own, extras=cfg)


def _per_term(cfg: Mapping[str, Any], key: str, what: str, check: Callable[[str, Any], Any]) -> dict[str, Any]:
    """``default_config()[key]`` (a dict over reward terms) updated by ``cfg[key]``, each value
    checked by ``check(its name, value)``."""
    values = dict(default_config()[key])
    terms = tuple(values)
    given = cfg[key]
    if not isinstance(given, Mapping):
        raise ValueError(f"{key} must be a dict {{term: {what}}} over {', '.join(terms)}, got {given!r}")
    for term, value in given.items():
        if term not in values:
            raise ValueError(f"unknown {key} term {term!r}; valid terms: {', '.join(terms)}")
        values[term] = check(f"{key}[{term!r}]", value)
    return values


def _scenario_names(scenario: Any) -> tuple[str, ...]:
    names = [scenario] if isinstance(scenario, str) else scenario
    if not isinstance(names, (list, tuple)) or not names:
        raise ValueError(f"scenario must be a name or a non-empty list of names; valid scenarios: "
                         f"{', '.join(SCENARIO_NAMES)}; got {scenario!r}")
    for name in names:
        if not isinstance(name, str) or name not in SCENARIO_NAMES:
            raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIO_NAMES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"scenario list has duplicates: {list(names)} (use scenario_weights to weight them)")
    return tuple(names)


def _options_of(name: str) -> tuple[str, ...]:
    if name == ROAD:
        return tuple(road_options({}).__dataclass_fields__)
    return scenario_options(name)


def _weights(spec: Any, names: tuple[str, ...]) -> np.ndarray:
    """Probabilities of the scenarios (uniform by default)."""
    if spec is None:
        w = np.ones(len(names))
    else:
        try:
            w = np.array([float(v) for v in spec])
        except (TypeError, ValueError):
            raise ValueError(f"scenario_weights must be numbers, one per scenario, got {spec!r}") from None
        if w.shape != (len(names),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"scenario_weights must be {len(names)} finite weights >= 0 with a positive sum "
                             f"(one per scenario of {list(names)}), got {spec!r}")
    return w / w.sum()


def _randomize_ranges(spec: Any, params: VehicleParams) -> dict[str, tuple[float, float]] | None:
    if spec is None or spec is False:
        return None
    if spec is True:
        return scaled_ranges({}, params)
    if not isinstance(spec, Mapping):
        raise ValueError(f"randomize must be None, True or a dict {{field: (low, high)}}, got {spec!r}")
    return _field_ranges("randomize", spec, multipliers=False)


def scaled_ranges(scale: Mapping[str, Any], params: VehicleParams,
                  name: str = "randomize_scale") -> dict[str, tuple[float, float]]:
    """``randomize``'s absolute ranges for vehicle ``params`` from multipliers of its fields:
    :data:`DEFAULT_RANDOMIZE`'s, each replaced or added to by ``scale`` ``{field: (low, high)}``
    (``0 < low <= high``; a bad one raises ValueError naming ``name``)."""
    merged = {**DEFAULT_RANDOMIZE, **_field_ranges(name, scale, multipliers=True)}
    return {k: (getattr(params, k) * lo, getattr(params, k) * hi) for k, (lo, hi) in merged.items()}


def _field_ranges(name: str, spec: Mapping[str, Any], multipliers: bool) -> dict[str, tuple[float, float]]:
    """``{field: (low, high)}`` of VehicleParams fields, checked: finite, low <= high, and for
    multipliers 0 < low."""
    fields = VehicleParams.scalar_fields()
    out = {}
    for key in sorted(spec):
        if key not in fields:
            raise ValueError(f"{name}: unknown VehicleParams field {key!r}; valid fields: {', '.join(fields)}")
        try:
            lo, hi = (float(v) for v in spec[key])
        except (TypeError, ValueError):
            raise ValueError(f"{name}[{key!r}] must be a (low, high) pair, got {spec[key]!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0.0 or not multipliers)):
            bound = "0 < low <= high (multipliers)" if multipliers else "low <= high"
            raise ValueError(f"{name}[{key!r}] must be finite with {bound}, got {(lo, hi)}")
        out[key] = (lo, hi)
    return out


def _obs_noise(spec: Any) -> np.ndarray | None:
    if spec is None:
        return None
    std = np.zeros(L.N_OBS)
    if isinstance(spec, Mapping):
        for key, value in spec.items():
            if key not in L.OBS_INDEX:
                raise ValueError(f"obs_noise: unknown observation field {key!r}; "
                                 f"valid fields: {', '.join(L.OBS_FIELDS)}")
            std[L.OBS_INDEX[key]] = nonnegative(f"obs_noise[{key!r}]", value)
    else:
        std[:] = nonnegative("obs_noise", spec)
    return std if np.any(std > 0) else None
