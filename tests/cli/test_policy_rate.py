"""A policy trained at a lower policy rate (the training env's ``control_frequency``) stepping a
faster env: ``TrainedPolicy`` holds each action for the whole number of env steps between its
decisions, so the env receives what the training env applied and the filtered fields advance
only on the observations training saw; a rate that is not a whole multiple, or a rollout at a
rate the policy was not built for, is refused naming both."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agv_env import OBS_INDEX

SPEC = {"lateral_error": 0.5}  # a filter whose state must advance only on decisions


def _model(rate: float) -> Any:
    """An untrained SAC for the core observation and one low-pass field (its random weights act)."""
    from stable_baselines3 import SAC

    from agv_env.sb3 import TrackingVecEnv
    from train.lowpass import LowPassVecEnv

    venv = LowPassVecEnv(TrackingVecEnv(1, scenario="circle", control_frequency=rate), SPEC)
    return SAC("MlpPolicy", venv, buffer_size=10, seed=3, policy_kwargs={"net_arch": [16]})


def _policy(model: Any, rate: float, env_rate: float | None = None, symmetrize: bool = True) -> Any:
    from train.lowpass import LowPass
    from train.trained import TrainedPolicy

    return TrainedPolicy(model, None, "voltage", LowPass(SPEC, rate), symmetrize, control_frequency=rate,
                         env_frequency=env_rate)


@pytest.mark.parametrize(("rates", "match"), [
    ((25.0, 60.0), r"env_frequency 60.0 Hz is not a whole multiple of the policy's rate 25.0 Hz; valid: 25, 50, 75"),
    ((100.0, 25.0), r"env_frequency 25.0 Hz is not a whole multiple of the policy's rate 100.0 Hz; valid: 100, 200"),
    ((25.0, math.nan), r"env_frequency must be a finite rate > 0 \[Hz\], got nan"),
    ((0.0, 100.0), r"control_frequency must be a finite rate > 0 \[Hz\], got 0.0"),
    ((25.0, True), r"env_frequency must be a finite rate > 0 \[Hz\], got True"),
])
def test_hold_steps_refuses_a_rate_that_is_not_a_whole_multiple(rates: tuple[Any, Any], match: str) -> None:
    from train.trained import hold_steps

    with pytest.raises(ValueError, match=match):
        hold_steps(*rates)


def test_hold_steps_counts_env_steps_per_decision() -> None:
    from train.trained import hold_steps

    assert [hold_steps(25.0, r) for r in (25.0, 50.0, 100.0, 200.0)] == [1, 2, 4, 8]
    assert hold_steps(30.0, 90.00000000001) == 3  # float noise in a recorded rate


def test_a_held_policy_drives_a_faster_env_as_it_drives_its_own_rate() -> None:
    """The same untrained policy (a filtered field, symmetrized) on the figure eight: at 25 Hz in
    a 25 Hz env, and held 4 steps in a 100 Hz env, the trajectories agree bit for bit at every
    decision, and between decisions the 100 Hz env got the held action."""
    from agv_env.evaluation import rollout

    model = _model(25.0)
    fields = ("t", "lateral_error", "heading_error", "speed", "u_steer", "u_drive")
    kwargs = {"seeds": [0, 1, 2], "fields": fields, "scenario": "figure_eight", "params": "thesis_perturbed",
              "horizon": 3.0}
    slow = rollout(_policy(model, 25.0), control_frequency=25.0, **kwargs)
    held = _policy(model, 25.0, env_rate=100.0)
    assert held.hold == 4
    fast = rollout(held, **kwargs)
    # the random policy leaves the corridor, which the faster env sees up to 30 ms sooner: compare
    # the steps before the first episode ends
    n = int(slow["length"].min())
    assert n >= 40
    for key in fields:
        np.testing.assert_array_equal(fast[key][:4 * n:4], slow[key][:n], err_msg=key)
    acts = fast["actions"][:4 * n].reshape(n, 4, 3, 2)
    np.testing.assert_array_equal(acts, np.repeat(slow["actions"][:n, None], 4, axis=1))
    assert np.ptp(slow["actions"][:, :, 0]) > 1e-3  # the policy's steering moves: the check is not vacuous


def test_rows_out_of_step_hold_and_filter_each_their_own() -> None:
    """Two rows whose episodes begin at different calls act, held 3 steps, as two single-row
    policies fed each its own row: a holding row's filter does not advance while another row
    decides."""
    model = _model(25.0)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(14, 2, 19)).astype(np.float32)
    obs[..., OBS_INDEX["lateral_error"]] *= 5.0
    starts = np.zeros((14, 2), dtype=bool)
    starts[0] = True
    starts[2, 1] = starts[7, 0] = starts[8, 1] = True
    both = _policy(model, 25.0, env_rate=75.0)
    rows = [_policy(model, 25.0, env_rate=75.0) for _ in range(2)]
    for k in range(len(obs)):
        act, _ = both.predict(obs[k], episode_start=starts[k])
        for j, single in enumerate(rows):
            want, _ = single.predict(obs[k, j:j + 1], episode_start=starts[k, j:j + 1])
            # a batch of one rounds torch's float32 products differently
            np.testing.assert_allclose(act[j], want[0], rtol=1e-5, atol=2e-7, err_msg=f"call {k}, row {j}")


def test_rollout_refuses_a_policy_built_for_another_rate() -> None:
    from agv_env.evaluation import rollout

    policy = _policy(_model(25.0), 25.0)
    with pytest.raises(ValueError, match=r"built to step an env at 25 Hz but the env's control_frequency is 100 Hz; "
                                         r"build it for the env's rate \(e.g. train.load_policy\(path, "
                                         r"env_frequency=100\)\)"):
        rollout(policy, seeds=[0], scenario="circle", horizon=0.1)


def _saved(tmp: Path, rate: float) -> Path:
    folder = tmp / f"run{rate:g}"
    folder.mkdir()
    _model(rate).save(folder / "model.zip")
    (folder / "args.json").write_text(json.dumps({"algo": "sac", "action_mode": "voltage", "obs_lowpass": SPEC,
                                                  "env_options": {"control_frequency": rate}}))
    return folder


def test_load_policy_reads_the_training_rate_and_the_bench_holds_to_its_own(tmp_path: Path) -> None:
    from train.registry import load_saved
    from train.trained import load_policy

    folder = _saved(tmp_path, 25.0)
    own = load_policy(folder, normalized=False)
    assert (own.control_frequency, own.env_frequency, own.hold) == (25.0, 25.0, 1)
    np.testing.assert_allclose(own.lowpass.decay, [math.exp(-1 / (25.0 * 0.5))])
    assert load_policy(folder, normalized=False, env_frequency=100.0).hold == 4
    bench = load_saved("slow", folder, "voltage")  # agv bench --policy slow=FOLDER: its envs step at 100 Hz
    assert (bench.control_frequency, bench.env_frequency, bench.hold) == (25.0, 100.0, 4)
    with pytest.raises(ValueError, match=r"policy 'odd': env_frequency 100.0 Hz is not a whole multiple of the "
                                         r"policy's rate 30.0 Hz; valid: 30, 60, 90"):
        load_saved("odd", _saved(tmp_path, 30.0), "voltage")
    # a run that does not record a rate was trained at the default
    (folder / "args.json").write_text(json.dumps({"algo": "sac", "action_mode": "voltage", "obs_lowpass": SPEC}))
    assert load_saved("plain", folder, "voltage").hold == 1


def test_shipped_policies_load_for_the_default_env_rate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A recipe shipped at 25 Hz loads held for the default 100 Hz envs, one seed or all."""
    from stable_baselines3.common.vec_env import VecNormalize

    import train.trained as trained

    (tmp_path / "sac" / "voltage").mkdir(parents=True)
    folder = _saved(tmp_path, 25.0).rename(tmp_path / "sac" / "voltage" / "s0")
    VecNormalize(_model(25.0).get_env(), norm_reward=False).save(str(folder / "vecnormalize.pkl"))
    monkeypatch.setattr(trained, "POLICIES_DIR", tmp_path)
    assert trained.load_default_policy("voltage", algo="sac", seed=0).hold == 4
    assert trained.load_default_policy("voltage", algo="sac", seed=0, env_frequency=25.0).hold == 1
    assert {s: p.hold for s, p in trained.load_default_policies("voltage", algo="sac").items()} == {0: 4}
