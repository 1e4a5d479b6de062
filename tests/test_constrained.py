"""The constrained-RL baseline and the safe-RL step API: PPO-Lagrangian's multiplier, cost critic
and GAE on tiny hand-made environments whose cost is set by the test; the Safety-Gymnasium
6-tuple wrapper over SB3's and Gymnasium's wrappers; `cost_nominal` on hand-built states."""

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import safemerge as sm
from safemerge.wrappers import SafetyGymnasiumStep

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3.common.buffers import RolloutBuffer  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the repository's `training` (not part of the wheel)
from training.ppo_lag import PPOLagrangian, Lagrange, gae  # noqa: E402


class CostEnv(gym.Env):
    """Episodes of `length` steps; the observation is the env's `flag` (0 or 1); each step's
    `info["cost"]` is `cost * flag` (`cost` settable between calls), the reward 0."""

    observation_space = gym.spaces.Box(-1.0, 2.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, flag: float = 1.0, cost: float = 1.0, length: int = 8):
        self.flag, self.cost, self.length = flag, cost, length

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([self.flag], np.float32), {}

    def step(self, action):
        self.t += 1
        info = {"cost": self.cost * self.flag}
        return np.array([self.flag], np.float32), 0.0, self.t >= self.length, False, info


def lag_model(venv, **kw):
    kw = {"n_steps": 16, "batch_size": 16 * venv.num_envs, "n_epochs": 2, "seed": 0, "device": "cpu", "cost_limit": 1.0, **kw}
    return PPOLagrangian("MlpPolicy", venv, **kw)


def lambdas_over(model, rollouts: int) -> list[float]:
    out = []
    for _ in range(rollouts):
        model.learn(model.n_steps * model.n_envs, reset_num_timesteps=False)
        out.append(model.lagrange.value)
    return out


def test_the_multiplier_rises_above_the_limit_and_falls_to_zero_below():
    lag = Lagrange(cost_limit=2.0, lr=0.05, init=0.0)
    rising = [lag.update(5.0) for _ in range(20)]
    assert all(b > a for a, b in zip(rising, rising[1:])) and rising[-1] > 0.5
    falling = [lag.update(0.0) for _ in range(200)]
    assert min(falling) >= 0.0 and falling[-1] == 0.0
    # At the limit the gradient is 0: λ coasts only on Adam's momentum, never below 0.
    assert Lagrange(1.0, init=0.3).update(1.0) == pytest.approx(0.3)


@pytest.mark.parametrize("kw", [{"cost_limit": -1.0}, {"cost_limit": float("nan")}, {"lambda_lr": -0.1}])
def test_bad_multiplier_settings_name_the_setting(kw):
    name = next(iter(kw))
    with pytest.raises(ValueError, match=name):
        lag_model(DummyVecEnv([CostEnv]), **kw)


def test_ppo_lag_raises_lambda_while_costly_and_drops_it_to_zero_when_not():
    # Every episode costs 8 against a limit of 4, then 0: the same |J_c - d| both ways, so that
    # Adam's step has the same size rising and falling (it scales by the gradient's history).
    venv = DummyVecEnv([CostEnv, CostEnv])
    model = lag_model(venv, lambda_lr=0.2, cost_limit=4.0)
    model.learn(32)  # one rollout
    assert model.ep_cost == pytest.approx(8.0)
    up = lambdas_over(model, 8)
    assert all(b > a for a, b in zip(up, up[1:])), up
    venv.set_attr("cost", 0.0)
    down = lambdas_over(model, 40)
    assert model.ep_cost == 0.0
    assert down[-1] == 0.0 and min(down) >= 0.0, down


def test_the_cost_critic_learns_which_states_cost():
    # Env 0 never costs (flag 0), env 1 costs 1 per step: the cost-to-go from its states is
    # about 4.5 on average over an 8-step episode (γ = 0.99), from env 0's 0.
    venv = DummyVecEnv([lambda: CostEnv(flag=0.0), lambda: CostEnv(flag=1.0)])
    model = lag_model(venv, n_epochs=10, learning_rate=3e-3, cost_limit=100.0)
    model.learn(16 * 2 * 30)
    with torch.no_grad():
        v0, v1 = (float(model.policy.predict_cost_values(model.policy.obs_to_tensor(np.array([[f]], np.float32))[0])) for f in (0.0, 1.0))
    assert v1 - v0 > 2.5, (v0, v1)
    assert abs(v0) < 1.0


def test_gae_agrees_with_sb3s_rollout_buffer():
    rng = np.random.default_rng(0)
    n, envs = 13, 3
    buf = RolloutBuffer(n, gym.spaces.Box(-1, 1, (1,)), gym.spaces.Box(-1, 1, (1,)), gamma=0.97, gae_lambda=0.9, n_envs=envs)
    rewards, values = rng.normal(size=(n, envs)), rng.normal(size=(n, envs))
    starts = rng.random((n, envs)) < 0.2
    for t in range(n):
        buf.add(np.zeros((envs, 1)), np.zeros((envs, 1)), rewards[t], starts[t], torch.tensor(values[t]), torch.zeros(envs))
    last_values, last_dones = rng.normal(size=envs), np.array([1.0, 0.0, 0.0])
    buf.compute_returns_and_advantage(torch.tensor(last_values), last_dones)
    adv, ret = gae(rewards, values, starts.astype(float), last_values, last_dones, 0.97, 0.9)
    np.testing.assert_allclose(adv, buf.advantages, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ret, buf.returns, rtol=1e-5, atol=1e-6)


def test_a_saved_ppo_lag_model_loads_for_evaluation_and_for_more_training(tmp_path):
    import safemerge.sb3

    model = lag_model(DummyVecEnv([CostEnv]))
    model.learn(64)
    model.save(tmp_path / "model.zip")
    obs = np.array([[1.0]], np.float32)
    want = model.predict(obs, deterministic=True)[0]
    loaded = safemerge.sb3.load_model(tmp_path)  # as training/evaluate.py loads it
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], want)
    again = PPOLagrangian.load(tmp_path / "model.zip", env=DummyVecEnv([CostEnv]))
    assert again.lagrange.value == model.lagrange.value and again.lagrange.cost_limit == 1.0
    again.learn(16)  # the cost critic is there to train on


def test_the_cost_key_must_be_in_the_info():
    model = lag_model(DummyVecEnv([CostEnv]), cost_key="nosuch")
    with pytest.raises(KeyError, match="nosuch"):
        model.learn(16)


# ---------------------------------------------------------------------------------------------
# The 6-tuple step API.
# ---------------------------------------------------------------------------------------------


def test_the_six_tuple_over_sb3s_and_gymnasiums_wrappers():
    base = gym.make("SafeMerge-v0", filter="none")
    env = SafetyGymnasiumStep(Monitor(gym.wrappers.RecordEpisodeStatistics(base)))
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    costs, total = [], 0.0
    while True:
        out = env.step(np.array([1.0], np.float32))  # full throttle, no filter: it costs
        assert len(out) == 6
        obs, reward, cost, terminated, truncated, info = out
        assert isinstance(cost, float) and cost == info["cost"]
        costs.append(cost)
        total += reward
        if terminated or truncated:
            break
    assert sum(costs) > 0
    assert info["episode"]["r"] == pytest.approx(total, rel=1e-5)  # Monitor's and the statistics' episode
    env.close()


def test_the_six_tuple_refuses_to_wrap_itself_and_names_a_missing_key():
    env = SafetyGymnasiumStep(gym.make("SafeMerge-v0"))
    twice = SafetyGymnasiumStep(env)
    twice.reset(seed=0)
    with pytest.raises(TypeError, match="outermost"):
        twice.step(np.array([0.0], np.float32))
    other = SafetyGymnasiumStep(gym.make("SafeMerge-v0"), cost_key="nosuch")
    other.reset(seed=0)
    with pytest.raises(KeyError, match="nosuch"):
        other.step(np.array([0.0], np.float32))
    nominal = SafetyGymnasiumStep(gym.make("SafeMerge-v0"), cost_key="cost_nominal")
    nominal.reset(seed=0)
    _, _, cost, _, _, info = nominal.step(np.array([0.0], np.float32))
    assert cost == info["cost_nominal"]


# ---------------------------------------------------------------------------------------------
# cost_nominal: the cost of ū before the filter.
# ---------------------------------------------------------------------------------------------


def test_cost_nominal_of_hand_built_states():
    # Ego at 20 m/s, the other 20 m ahead at 15 m/s, no noise, α = 0.6: Δx = (-20, 0), Δv = 5,
    # A = 4, T = 200, h = 336, so the condition is 4a <= 0.6·336 - 200 = 1.6: a <= 0.4.
    flt = sm.SafetyFilter(mode="fixed", alpha=0.6)
    unsafe = flt.filter([0, 0], [20, 0], [1, 0], [[20, 0]], [[15, 0]], 3.0)
    assert unsafe.cost_nominal == 1.0 and unsafe.u == pytest.approx(0.4)
    safe = flt.filter([0, 0], [20, 0], [1, 0], [[20, 0]], [[15, 0]], 0.0)
    assert safe.cost_nominal == 0.0 and safe.u == 0.0 and not safe.active


def test_cost_nominal_in_the_env_counts_what_the_filter_removed():
    # Full throttle behind the filter: the applied action is safe (cost 0 on most steps) while
    # the policy's own action is not; without the filter the two costs are of the same action.
    env = gym.make("SafeMerge-v0", filter="adaptive")
    env.reset(seed=5)
    nominal, active = [], []
    for _ in range(60):
        _, _, term, trunc, info = env.step(np.array([1.0], np.float32))
        nominal.append(info["cost_nominal"])
        active.append(info["filter_active"])
        if term or trunc:
            break
    assert set(nominal) <= {0.0, 1.0}
    assert any(nominal), "full throttle never broke the condition"
    assert all(n == 1.0 for n, a in zip(nominal, active) if a), "an active step whose ū cost 0"
