"""Code nobody here wrote, learning on flapai's env: Stable-Baselines3's DQN on the features."""

import gymnasium
import numpy as np
import torch

import flapai

REWARDS = {"alive": 0.1, "pipe": 1.0, "death": -1.0}
# The features are pixels; a user scales them to about [-1, 1] for an MLP (unscaled, this DQN
# learns nothing in 40k steps: 62 steps per episode against the random policy's 61).
SCALE = np.float32([1 / 288, 1 / 512, 1 / 10])


def make():
    env = flapai.FlappyBirdEnv(rewards=REWARDS, max_steps=2000)
    space = gymnasium.spaces.Box(-4.0, 4.0, (3,), np.float32)
    return gymnasium.wrappers.TransformObservation(env, lambda o: o * SCALE, space)


def mean_steps(act, episodes, first_course):
    env = make()
    total = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=first_course + k)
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
    model = DQN(
        "MlpPolicy", make(), learning_rate=5e-4, buffer_size=50_000, learning_starts=1000,
        exploration_fraction=0.2, exploration_final_eps=0.01, target_update_interval=1000,
        train_freq=4, gamma=0.99, policy_kwargs=dict(net_arch=[64, 64]), seed=0, verbose=0,
    )
    model.learn(total_timesteps=40_000)
    rng = np.random.default_rng(0)
    # On validation courses (seeds from 2e9), 20 episodes capped at 2000 steps.
    random = mean_steps(lambda _: int(rng.random() < 0.1), 20, 2_000_000_000)
    learned = mean_steps(lambda o: int(model.predict(o, deterministic=True)[0]), 20, 2_000_000_000)
    print(f"mean episode length: random {random:.1f}, DQN {learned:.1f}")
    assert learned > 3 * random
