"""SAC fine-tuning that stays near the expert: the BC-regularised actor loss of TD3+BC, and
the critic update used both by it and by the warm start's critic-only fit."""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update


class BCRegularizedSAC(SAC):
    """SAC whose actor loss also keeps the actor near the expert, as TD3+BC does (Fujimoto &
    Gu 2021), so that fine-tuning from a warm start cannot drift far from it on a critic that
    is still poor:

        L_pi = (alpha log pi(a|s) - min_i Q_i(s, a)) / mean|Q| + w * ||mu(s_e) - a_e||^2

    (s, a ~ the replay buffer; (s_e, a_e) ~ the warm start's expert-labelled states, a batch of
    the same size). Dividing by the batch's mean |Q| makes w independent of the reward scale;
    w = 0.4 is TD3+BC's alpha = 2.5. The critic and the entropy coefficient learn as in SAC.
    Without demonstrations (or with w = 0) it is SAC.
    """

    bc_weight: float = 0.0
    demo_obs: th.Tensor | None = None
    demo_labels: th.Tensor | None = None

    def set_demonstrations(self, obs: np.ndarray, labels: np.ndarray, weight: float) -> None:
        self.demo_obs = th.as_tensor(obs, dtype=th.float32, device=self.device)
        self.demo_labels = th.as_tensor(labels, dtype=th.float32, device=self.device)
        self.bc_weight = float(weight)

    def _excluded_save_params(self) -> list[str]:  # the demonstrations live in transitions.npz
        return [*super()._excluded_save_params(), "demo_obs", "demo_labels"]

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self.demo_obs is None or self.bc_weight <= 0.0:
            return super().train(gradient_steps, batch_size)
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        names = ("actor_loss", "critic_loss", "bc_loss", "ent_coef")  # logged as train/<name>
        logged: dict[str, list[float]] = {k: [] for k in names}
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            logged["ent_coef"].append(float(ent_coef))

            critic_loss = critic_step(self, data, ent_coef)

            q_pi = th.min(th.cat(self.critic(data.observations, actions_pi), dim=1), dim=1)[0]
            scale = q_pi.abs().mean().detach().clamp(min=1e-6)
            idx = th.randint(len(self.demo_obs), (batch_size,), device=self.device)
            mean_action = self.actor(self.demo_obs[idx], deterministic=True)
            bc_loss = th.nn.functional.mse_loss(mean_action, self.demo_labels[idx])
            actor_loss = (ent_coef * log_prob.squeeze(1) - q_pi).mean() / scale
            actor_loss = actor_loss + self.bc_weight * bc_loss
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            logged["critic_loss"].append(critic_loss)
            logged["actor_loss"].append(float(actor_loss.item()))
            logged["bc_loss"].append(float(bc_loss.item()))
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logged.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))


def critic_step(model: SAC, data, ent_coef: th.Tensor) -> float:  # noqa: ANN001
    """One SAC critic update on a replay batch (twin Q, entropy-regularised soft target), then
    the Polyak average of the target network; returns the loss."""
    policy = model.policy
    with th.no_grad():
        next_actions, next_log_prob = policy.actor.action_log_prob(data.next_observations)
        next_q = th.cat(policy.critic_target(data.next_observations, next_actions), dim=1)
        next_q = th.min(next_q, dim=1, keepdim=True)[0] - ent_coef * next_log_prob.reshape(-1, 1)
        target = data.rewards + (1 - data.dones) * model.gamma * next_q
    qs = policy.critic(data.observations, data.actions)
    loss = 0.5 * sum(th.nn.functional.mse_loss(q, target) for q in qs)
    policy.critic.optimizer.zero_grad()
    loss.backward()
    policy.critic.optimizer.step()
    polyak_update(policy.critic.parameters(), policy.critic_target.parameters(), model.tau)
    return float(loss.item())


def fit_critic(model: SAC, steps: int) -> list[float]:
    """SAC's critic update (twin Q, entropy-regularised soft target, Polyak-averaged target
    network) without touching the actor or the entropy coefficient; returns the losses."""
    losses = []
    ent_coef = (
        th.exp(model.log_ent_coef.detach())
        if model.log_ent_coef is not None
        else th.tensor(float(model.ent_coef_tensor))
    )
    for _ in range(steps):
        data = model.replay_buffer.sample(model.batch_size, env=model._vec_normalize_env)
        losses.append(critic_step(model, data, ent_coef))
    return losses
