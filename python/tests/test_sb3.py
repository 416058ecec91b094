"""Code nobody here wrote, learning on flapai's env: Stable-Baselines3's DQN on the features."""

import numpy as np
import torch

import flapai

REWARDS = {"alive": 0.1, "pipe": 1.0, "death": -1.0}


def mean_steps(act, episodes, seed):
    env = flapai.FlappyBirdEnv(rewards=REWARDS, max_steps=2000)
    total = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        while True:
            obs, _, term, trunc, _ = env.step(act(obs))
            total += 1
            if term or trunc:
                break
    return total / episodes


def test_sb3_dqn_learns_to_outlive_the_random_policy():
    from stable_baselines3 import DQN

    torch.manual_seed(0)
    torch.set_num_threads(1)
    env = flapai.FlappyBirdEnv(rewards=REWARDS, max_steps=2000)
    model = DQN(
        "MlpPolicy", env, learning_rate=1e-3, buffer_size=50_000, learning_starts=1000,
        exploration_fraction=0.3, exploration_final_eps=0.02, target_update_interval=500,
        train_freq=4, gamma=0.99, policy_kwargs=dict(net_arch=[64, 64]), seed=0, verbose=0,
    )
    model.learn(total_timesteps=40_000)
    rng = np.random.default_rng(0)
    random = mean_steps(lambda _: int(rng.random() < 0.1), 20, 2_000_000_000)
    learned = mean_steps(lambda o: int(model.predict(o, deterministic=True)[0]), 20, 2_000_000_000)
    print(f"mean episode length: random {random:.1f}, DQN {learned:.1f}")
    assert learned > 1.5 * random
