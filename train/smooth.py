"""Smoothness regularization of an off-policy actor (CAPS: Mysore et al., "Regularizing Action
Policies for Smooth Control with Reinforcement Learning", ICRA 2021).

A policy that switches its steering voltage from step to step can score as well as a smooth one
on the reward, and the reward's own rate term cannot teach it otherwise: it depends on the
previous action, which the observation does not hold, so the critic sees it only on average.
CAPS adds two terms to the actor's loss instead, on states drawn from the replay buffer:

- temporal: ``lambda_T * ||mu(s_t) - mu(s_t+1)||``, consecutive states should get close actions
  (transitions that terminated are left out: their next state is the end);
- spatial: ``lambda_S * ||mu(s) - mu(s + eps)||``, ``eps ~ N(0, sigma^2)`` in the normalized
  observation's units, nearby states should get close actions,

with ``mu`` the deterministic action (SAC's squashed mean, TD3's actor) and ``||.||`` the
Euclidean norm over the normalized action, as in the paper. The terms are added to the gradient
that stable-baselines3's update has just computed, by a step pre-hook on the actor's optimizer,
so the algorithm's own update runs unchanged; they draw their own batch of ``batch_size`` states
from the buffer, so the regularized loss is the paper's in expectation. The default 64 states
keep the terms at about a tenth of an update's time (256 cost half of it on two cores), and a
regularizer's gradient needs no more.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SMOOTH_BATCH", "add_smoothness"]

SMOOTH_BATCH = 64  # states per update that the terms are averaged over


def add_smoothness(model: Any, temporal: float, spatial: float, sigma: float,
                   batch_size: int = SMOOTH_BATCH) -> Any:
    """Add the CAPS terms to every update of ``model``'s actor (SAC or TD3).

    Call it on each model built or loaded for training (the hook lives on the optimizer object,
    not in the saved file); a loaded model for inference needs nothing.

    :param model: a stable-baselines3 SAC or TD3 with its replay buffer
    :param temporal: weight lambda_T of the temporal term (>= 0)
    :param spatial: weight lambda_S of the spatial term (>= 0)
    :param sigma: std of the spatial term's perturbation, in normalized observation units (> 0)
    :param batch_size: states drawn from the replay buffer at each update for the terms
    :return: the hook's handle (``.remove()`` takes the terms off again)
    """
    import torch as th
    from stable_baselines3 import SAC

    deterministic = {"deterministic": True} if isinstance(model, SAC) else {}
    actor = model.actor

    def regularize(optimizer: Any, args: Any, kwargs: Any) -> None:
        data = model.replay_buffer.sample(batch_size, env=model._vec_normalize_env)
        s, s_next = data.observations, data.next_observations
        with th.enable_grad():
            n = s.shape[0]
            mu = actor(th.cat([s, s_next, s + sigma * th.randn_like(s)]), **deterministic)
            mu_s, mu_next, mu_near = mu[:n], mu[n:2 * n], mu[2 * n:]
            alive = 1.0 - data.dones.reshape(-1)
            loss_t = ((mu_s - mu_next).norm(dim=1) * alive).sum() / alive.sum().clamp(min=1.0)
            loss_s = (mu_s - mu_near).norm(dim=1).mean()
            (temporal * loss_t + spatial * loss_s).backward()
        model.logger.record_mean("train/smooth_temporal", loss_t.item())
        model.logger.record_mean("train/smooth_spatial", loss_s.item())

    return actor.optimizer.register_step_pre_hook(regularize)
