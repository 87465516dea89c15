"""The CAPS smoothness terms (train/smooth.py) do what they claim: a regularized actor maps
consecutive and nearby states to closer actions than the same updates without the terms."""

from __future__ import annotations

import copy

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # a 2,000-step SAC run on Pendulum-v1 behind every test


def _distances(model, sigma: float) -> tuple[float, float]:
    """Mean temporal and spatial action distances of ``model``'s deterministic actor on its buffer."""
    import torch as th

    np.random.seed(1)  # noqa: NPY002 - SB3's buffer samples from the global generator
    th.manual_seed(1)
    data = model.replay_buffer.sample(2048)
    with th.no_grad():
        mu = model.actor(data.observations, deterministic=True)
        mu_next = model.actor(data.next_observations, deterministic=True)
        mu_near = model.actor(data.observations + sigma * th.randn_like(data.observations), deterministic=True)
    return float((mu - mu_next).norm(dim=1).mean()), float((mu - mu_near).norm(dim=1).mean())


@pytest.fixture(scope="module")
def filled() -> object:
    """A small SAC on Pendulum-v1 after 2,000 steps: a buffer of visited states and an actor
    past its initialization."""
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [32, 32]}, learning_starts=1000,
                batch_size=64, seed=0, device="cpu")
    model.learn(2000)
    return model


@pytest.mark.parametrize("term", ["temporal", "spatial"])
def test_each_term_makes_the_actor_smoother_than_the_same_updates_without_it(filled: object, term: str) -> None:
    from stable_baselines3.common.logger import configure

    from train.smooth import add_smoothness

    sigma = 0.3
    runs = {}
    for weight in (0.0, 30.0):  # Pendulum's returns are in the hundreds: its critic's gradients are large
        model = copy.deepcopy(filled)
        model.set_logger(configure(None, []))
        handle = add_smoothness(model, weight if term == "temporal" else 0.0,
                                weight if term == "spatial" else 0.0, sigma)
        model.train(200, batch_size=64)
        handle.remove()
        runs[weight] = _distances(model, sigma)
    k = 0 if term == "temporal" else 1
    assert runs[30.0][k] < 0.5 * runs[0.0][k], runs
    assert runs[30.0][k] > 0.0  # smoother, not a constant: the terms do not collapse the policy here


def test_the_hook_comes_off_and_leaves_the_update_as_stable_baselines3_makes_it(filled: object) -> None:
    import torch as th
    from stable_baselines3.common.logger import configure

    from train.smooth import add_smoothness

    states = []
    for hooked in (False, True):
        model = copy.deepcopy(filled)
        model.set_logger(configure(None, []))
        if hooked:
            add_smoothness(model, 1.0, 1.0, 0.1).remove()
        np.random.seed(2)  # noqa: NPY002
        th.manual_seed(2)
        model.train(5, batch_size=64)
        states.append(model.actor.state_dict())
    for name, value in states[0].items():
        assert th.equal(value, states[1][name]), name
