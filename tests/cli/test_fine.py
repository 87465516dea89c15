"""`obs_fine` (train/fine.py): the fine copies a policy sees in training are tanh(field / scale)
of the raw field, after any low-pass filtered fields, and a trained policy's `predict` sees the
same in any rollout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agv_env import OBS_INDEX

SPEC = {"lateral_error": 0.1, "heading_error": 0.02}


def test_wrapper_appends_tanh_of_each_field_over_its_scale_terminal_observations_too() -> None:
    from agv_env.sb3 import TrackingVecEnv
    from train.fine import FineVecEnv

    venv = FineVecEnv(TrackingVecEnv(3, full_info=False, scenario="sine_heading", horizon=0.3), SPEC)
    assert venv.observation_space.shape == (21,)
    np.testing.assert_array_equal(venv.observation_space.low[19:], [-1, -1])
    np.testing.assert_array_equal(venv.observation_space.high[19:], [1, 1])
    venv.seed(4)
    rng = np.random.default_rng(0)
    seen = [venv.reset()]
    ends = 0
    for _ in range(65):  # two episodes ended by the horizon in each sub-env, a third begun
        o, _, done, infos = venv.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
        seen.append(o)
        for i in np.flatnonzero(done):
            end = infos[i]["terminal_observation"]
            ends += 1
            assert end.shape == (21,)
            for j, (name, scale) in enumerate(SPEC.items()):
                assert np.isclose(end[19 + j], np.tanh(end[OBS_INDEX[name]] / scale), rtol=1e-6, atol=1e-7)
    assert ends == 6
    obs = np.concatenate(seen)
    for j, (name, scale) in enumerate(SPEC.items()):
        np.testing.assert_allclose(obs[:, 19 + j], np.tanh(obs[:, OBS_INDEX[name]].astype(np.float64) / scale),
                                   rtol=1e-6, atol=1e-7)
    # random steering from rest: the lateral error stays within a scale, so the copy is nearly linear there
    lat = obs[:, OBS_INDEX["lateral_error"]]
    assert np.abs(lat).max() > 1e-3 and not np.allclose(obs[:, 19], lat)


def test_fine_copies_come_after_the_filtered_fields() -> None:
    from agv_env.sb3 import TrackingVecEnv
    from train.fine import FineVecEnv
    from train.lowpass import LowPassVecEnv

    venv = FineVecEnv(LowPassVecEnv(TrackingVecEnv(2, full_info=False, scenario="circle"),
                                    {"speed_error": 1.0}), {"lateral_error": 0.5})
    assert venv.observation_space.shape == (21,)
    venv.seed(0)
    obs = venv.reset()
    for _ in range(5):
        obs = venv.step(np.full((2, 2), 0.5, np.float32))[0]
    assert np.all(np.abs(obs[:, 19]) > 0.1)  # the filtered speed error, in m/s (the speed lags its reference)
    np.testing.assert_allclose(obs[:, 20], np.tanh(obs[:, OBS_INDEX["lateral_error"]] / 0.5), rtol=1e-6, atol=1e-7)


def test_the_copy_keeps_resolution_near_the_path_that_normalization_takes_from_the_field() -> None:
    """Normalized by the running statistics of a heavy-tailed field (most samples small, a few
    metres), 2 cm near the path is a far larger step in the fine copy than in the field itself."""
    from train.fine import Fine

    rng = np.random.default_rng(0)
    lat = np.concatenate([rng.normal(0.0, 0.05, 9000), rng.normal(0.0, 8.0, 1000)])
    obs = np.zeros((lat.size, 19), np.float32)
    obs[:, OBS_INDEX["lateral_error"]] = lat
    seen = Fine({"lateral_error": 0.1})(obs)
    raw_std, fine_std = seen[:, OBS_INDEX["lateral_error"]].std(), seen[:, 19].std()
    step_raw = 0.02 / raw_std
    step_fine = (np.tanh(0.02 / 0.1) - np.tanh(0.0)) / fine_std
    assert raw_std > 2.0 and step_fine > 20 * step_raw


@pytest.mark.parametrize("spec, match", [
    ({"lateral_eror": 0.1}, "unknown observation field 'lateral_eror'; valid choices: heading_error"),
    ({"lateral_error": 0.0}, "finite scale > 0"),
    ({"lateral_error": -0.1}, "finite scale > 0"),
    ({"lateral_error": float("nan")}, "finite scale > 0"),
    ({"lateral_error": True}, "finite scale > 0"),
    ({"lateral_error": "0.1"}, "finite scale > 0"),
    (["lateral_error"], "JSON object"),
])
def test_bad_specs_are_refused_naming_the_problem(spec: object, match: str) -> None:
    from train.fine import validate_fine

    with pytest.raises(ValueError, match=match):
        validate_fine(spec)


def test_agv_train_refuses_a_bad_spec_before_making_a_run_folder(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from train.cli import main

    out = tmp_path / "runs"
    assert main(["train", "--algo", "sac", "--obs-fine", '{"lateral_error": 0}', "--out", str(out)]) == 2
    assert "obs_fine['lateral_error'] must be a finite scale > 0" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_trained_policy_sees_in_a_rollout_what_training_saw(tmp_path: Path) -> None:
    """A short SAC run with a filter and fine copies: ``load_policy`` appends both inside
    ``predict``, so its actions on raw observations are the model's on the training env's
    (wrapped, normalized) observations."""
    from tests.cli.test_lowpass import assert_predict_sees_what_training_saw

    policy = assert_predict_sees_what_training_saw(tmp_path, {"lateral_error": 0.3}, SPEC)
    assert policy.fine.fields == tuple(SPEC) and policy.lowpass.fields == ("lateral_error",)
