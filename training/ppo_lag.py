"""PPO-Lagrangian on SB3's PPO: the constrained-RL baseline beside the safety filter.

The agent maximises the return subject to E[episode cost] <= d (a CMDP), with nothing filtering
its actions. As in Ray, Achiam and Amodei (2019), "Benchmarking safe exploration in deep
reinforcement learning", and OmniSafe's PPOLag:

- a cost critic V_c (its own MLP, inside the policy so that `model.zip` holds it) learns the
  discounted cost-to-go of `info["cost"]` by regression on GAE(λ) cost returns;
- the multiplier λ >= 0 rises while the mean episode cost J_c of the last rollout is above d and
  falls while it is below: one Adam step on the loss -λ·(J_c - d) per rollout, then λ is projected
  onto λ >= 0 (OmniSafe's defaults: initial λ 0.001, learning rate 0.035);
- the policy takes PPO's clipped step on the advantage (Â_r - λ·Â_c) / (1 + λ), where Â_r and
  Â_c are the reward and cost advantages standardised over the rollout; dividing by 1 + λ keeps
  the step's scale as λ grows.

    python -m training.train --algo ppo_lag --cost-limit 1.0 --filter none --out runs/ppo_lag

The cost of a step is `info["cost"]` (1.0 when a distance is below R_safe after the step), so an
episode's cost counts its steps below R_safe. λ and J_c go to the logger (TensorBoard:
`lagrangian/lambda`, `lagrangian/ep_cost`) every rollout.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy

# OmniSafe's PPOLag defaults for the multiplier.
LAMBDA_INIT = 0.001
LAMBDA_LR = 0.035


class Lagrange:
    """The multiplier λ >= 0 of the constraint J_c <= d, by projected gradient ascent with Adam."""

    def __init__(self, cost_limit: float, lr: float = LAMBDA_LR, init: float = LAMBDA_INIT):
        for name, v in (("cost_limit", cost_limit), ("lambda_lr", lr), ("lambda_init", init)):
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"invalid {name} {v!r} (expected a finite number >= 0)")
        self.cost_limit, self.lr = float(cost_limit), float(lr)
        self._lam = th.nn.Parameter(th.tensor(float(init)))
        self._opt = th.optim.Adam([self._lam], lr=lr)

    @property
    def value(self) -> float:
        return float(self._lam.detach())

    def update(self, ep_cost: float) -> float:
        """One step on -λ·(J_c - d) (λ grows while J_c > d), then λ := max(λ, 0); returns λ."""
        self._opt.zero_grad()
        loss = -self._lam * (float(ep_cost) - self.cost_limit)
        loss.backward()
        self._opt.step()
        with th.no_grad():
            self._lam.clamp_(min=0.0)
        return self.value


def gae(
    rewards: np.ndarray, values: np.ndarray, episode_starts: np.ndarray, last_values: np.ndarray,
    last_dones: np.ndarray, gamma: float, lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """GAE(λ) advantages and returns of (n_steps, n_envs) arrays, with SB3's conventions:
    `episode_starts[t]` marks a step that begins an episode, `last_dones` the envs whose episode
    ended with the rollout's last step (no bootstrap from `last_values` there)."""
    advantages = np.zeros_like(rewards, dtype=np.float64)
    running = np.zeros(rewards.shape[1])
    for t in reversed(range(rewards.shape[0])):
        if t == rewards.shape[0] - 1:
            not_done, next_values = 1.0 - last_dones, last_values
        else:
            not_done, next_values = 1.0 - episode_starts[t + 1], values[t + 1]
        delta = rewards[t] + gamma * next_values * not_done - values[t]
        running = delta + gamma * lam * not_done * running
        advantages[t] = running
    return advantages, advantages + values


def _standardised(x: np.ndarray) -> np.ndarray:
    return (x - x.mean()) / (x.std() + 1e-8)


class CostActorCriticPolicy(ActorCriticPolicy):
    """SB3's actor-critic with a cost critic beside the value net (same layer sizes), trained by
    its own Adam: the PPO step leaves it alone, and `model.zip` saves it with the policy."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        # The value net's hidden sizes (net_arch is a list shared by both nets, or a dict).
        arch = self.net_arch
        hidden = arch.get("vf", []) if isinstance(arch, dict) else arch
        sizes = [self.features_dim, *hidden, 1]
        layers: list[th.nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(th.nn.Linear(a, b))
            if i < len(sizes) - 2:
                layers.append(self.activation_fn())
        self.cost_net = th.nn.Sequential(*layers)
        self.cost_optimizer = self.optimizer_class(self.cost_net.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def predict_cost_values(self, obs) -> th.Tensor:
        features = super(ActorCriticPolicy, self).extract_features(obs, self.vf_features_extractor)
        return self.cost_net(features)


class _CostRecorder(BaseCallback):
    """Records each rollout step's cost (`info[key]`, bootstrapped with γ·V_c at a time-limit
    truncation, as SB3 bootstraps the reward) and the costs of the episodes that end."""

    def __init__(self, key: str = "cost"):
        super().__init__()
        self.key = key
        self.episode_costs: list[float] = []

    def _on_training_start(self) -> None:
        self._running = np.zeros(self.training_env.num_envs)

    def _on_rollout_start(self) -> None:
        model = self.model
        self.costs = np.zeros((model.n_steps, model.n_envs))
        self.step = 0
        self.episode_costs = []

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        model = self.model
        for i, info in enumerate(infos):
            if self.key not in info:
                raise KeyError(f"ppo_lag: the env's info has no {self.key!r} (the cost key); keys: {sorted(info)}")
            c = float(info[self.key])
            self._running[i] += c
            if dones[i]:
                self.episode_costs.append(self._running[i])
                self._running[i] = 0.0
                terminal = info.get("terminal_observation")
                if terminal is not None and info.get("TimeLimit.truncated", False):
                    with th.no_grad():
                        obs = model.policy.obs_to_tensor(terminal)[0]
                        c += model.gamma * float(model.policy.predict_cost_values(obs)[0])
            self.costs[self.step, i] = c
        self.step += 1
        return True


class PPOLagrangian(PPO):
    """PPO with a Lagrangian cost constraint (module docstring). `cost_limit`: d, the allowed mean
    episode cost; `cost_key`: the info key of a step's cost. Other arguments are PPO's, except
    `normalize_advantage`, which is off: the advantages are standardised per rollout here, the
    reward and the cost part each, before they are mixed."""

    def __init__(
        self, policy=CostActorCriticPolicy, env=None, cost_limit: float = 1.0, lambda_lr: float = LAMBDA_LR,
        lambda_init: float = LAMBDA_INIT, cost_key: str = "cost", _init_setup_model: bool = True, **kwargs,
    ):
        if policy == "MlpPolicy":
            policy = CostActorCriticPolicy
        if not (isinstance(policy, type) and issubclass(policy, CostActorCriticPolicy)):
            raise ValueError(f"invalid policy {policy!r} (expected CostActorCriticPolicy or 'MlpPolicy')")
        kwargs["normalize_advantage"] = False
        self.lagrange = Lagrange(cost_limit, lambda_lr, lambda_init)
        self.cost_key = cost_key
        # The mean episode cost of the last rollout (None until an episode has ended).
        self.ep_cost: Optional[float] = None
        super().__init__(policy, env, _init_setup_model=_init_setup_model, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_costs", "_cost_obs", "_cost_adv", "_cost_returns"]

    def _init_callback(self, callback, progress_bar: bool = False):
        self._costs = _CostRecorder(self.cost_key)
        callbacks = [] if callback is None else list(callback) if isinstance(callback, list) else [callback]
        return super()._init_callback([self._costs, *callbacks], progress_bar)

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        if not super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps):
            return False
        buf = rollout_buffer
        # Step-major, as collected: PPO's train() flattens the buffer env-major later, so the cost
        # critic's inputs are kept here, in the order of the cost returns.
        self._cost_obs = th.as_tensor(buf.observations.reshape(-1, *buf.obs_shape), device=self.device)
        with th.no_grad():
            values = self.policy.predict_cost_values(self._cost_obs).cpu().numpy().reshape(buf.buffer_size, buf.n_envs)
            last = self.policy.predict_cost_values(self.policy.obs_to_tensor(self._last_obs)[0]).cpu().numpy().ravel()
        self._cost_adv, self._cost_returns = gae(
            self._costs.costs, values, buf.episode_starts, last, self._last_episode_starts.astype(np.float64),
            self.gamma, self.gae_lambda,
        )
        if self._costs.episode_costs:
            self.ep_cost = float(np.mean(self._costs.episode_costs))
        return True

    def train(self) -> None:
        buf = self.rollout_buffer
        if self.ep_cost is not None:
            self.lagrange.update(self.ep_cost)
        lam = self.lagrange.value
        buf.advantages = ((_standardised(buf.advantages) - lam * _standardised(self._cost_adv)) / (1.0 + lam)).astype(np.float32)
        super().train()
        self._train_cost_critic()
        self.logger.record("lagrangian/lambda", lam)
        self.logger.record("lagrangian/cost_limit", self.lagrange.cost_limit)
        if self.ep_cost is not None:
            self.logger.record("lagrangian/ep_cost", self.ep_cost)

    def _train_cost_critic(self) -> None:
        """n_epochs of minibatch regression of V_c on the rollout's cost returns."""
        policy, obs = self.policy, self._cost_obs
        target = th.as_tensor(self._cost_returns.reshape(-1, 1), dtype=th.float32, device=self.device)
        n = obs.shape[0]
        losses = []
        for _ in range(self.n_epochs):
            for idx in th.randperm(n).split(self.batch_size):
                loss = th.nn.functional.mse_loss(policy.predict_cost_values(obs[idx]), target[idx])
                policy.cost_optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(policy.cost_net.parameters(), self.max_grad_norm)
                policy.cost_optimizer.step()
                losses.append(loss.item())
        self.logger.record("train/cost_value_loss", float(np.mean(losses)))
