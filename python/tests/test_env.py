"""The single env: Gymnasium's and Stable-Baselines3's checkers, seeding, the CLI's game."""

import json
import subprocess

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flapai

KINDS = [("features", 1), ("state", 1), ("frames", 1), ("frames", 4)]


@pytest.mark.parametrize("observation,k", KINDS)
@pytest.mark.parametrize("physics", ["ple", "classic"])
def test_gymnasium_check_env(observation, k, physics):
    env = flapai.FlappyBirdEnv(
        physics=physics, observation=observation, frame_stack=k, render_mode="rgb_array"
    )
    check_env(env)
    made = gymnasium.make("flapai/FlappyBird-v0", observation=observation, frame_stack=k)
    check_env(made.unwrapped)


@pytest.mark.parametrize("observation,k", KINDS)
def test_stable_baselines3_check_env(observation, k):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(flapai.FlappyBirdEnv(observation=observation, frame_stack=k), warn=True)


def random_actions(n, seed, p_flap=0.1):
    return (np.random.default_rng(seed).random(n) < p_flap).astype(np.int64)


def play(env, actions, seed=None, options=None):
    """Observations, rewards and flags of one episode (stopping at its end)."""
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, False, False, info["score"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(int(a))
        out.append((obs, r, term, trunc, info["score"]))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("observation,k", KINDS)
def test_same_seed_same_episode(observation, k):
    actions = random_actions(3000, 1)
    a = flapai.FlappyBirdEnv(observation=observation, frame_stack=k)
    b = flapai.FlappyBirdEnv(observation=observation, frame_stack=k)
    first = play(a, actions, seed=123)
    assert len(first) > 20
    for x, y in zip(first, play(b, actions, seed=123), strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    # Another seed, another course; the same env reseeded gives the first again.
    other = play(a, actions, seed=124)
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(first, other))
    again = play(a, actions, seed=123)
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(first, again, strict=True))


def test_unseeded_resets_go_on_with_the_stream():
    env = flapai.FlappyBirdEnv(observation="state")
    env.reset(seed=5)
    starts = [env.reset()[0] for _ in range(5)]
    # The courses differ from one reset to the next (the gaps of the first pipes).
    assert len({tuple(s[3:5]) for s in starts} | {tuple(s[6:8]) for s in starts}) > 2
    env2 = flapai.FlappyBirdEnv(observation="state")
    env2.reset(seed=5)
    for s in starts:
        np.testing.assert_array_equal(s, env2.reset()[0])


def trace(flapai_bin, actions, *, seed=None, gaps=None, physics="ple"):
    cmd = [flapai_bin, "trace", "--physics", physics, "--actions", ",".join(map(str, actions))]
    if gaps is not None:
        cmd += ["--gaps", ",".join(map(str, gaps))]
    else:
        cmd += ["--seed", str(seed)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return [json.loads(line) for line in out.splitlines()]


@pytest.mark.parametrize("physics", ["ple", "classic"])
def test_a_seed_plays_the_command_lines_course(flapai_bin, physics):
    actions = random_actions(400, 7, p_flap=0.08)
    for seed in (0, 3, 1_000_000_000):
        lines = trace(flapai_bin, actions, seed=seed, physics=physics)
        state = flapai.FlappyBirdEnv(physics=physics, observation="state")
        features = flapai.FlappyBirdEnv(physics=physics)
        state.reset(seed=seed)
        features.reset(seed=seed)
        assert len(lines) > 30
        for line, a in zip(lines, actions):
            s, r, term, _, info = state.step(int(a))
            f, *_ = features.step(int(a))
            # Bit for bit: the same f64 values the trace prints, and the f32 features of them.
            assert (s[0], s[1], s[2]) == (line["y"], line["vel"], line["x_diff"])
            assert s[4] - s[0] == line["y_diff"]
            assert f.tolist() == np.float32([line["x_diff"], line["y_diff"], line["vel"]]).tolist()
            assert (r, term, info["score"]) == (line["reward"], line["terminated"], line["score"])


def test_given_gaps_play_like_the_command_line(flapai_bin):
    gaps = [60, 150, 90, 200, 40, 120, 180, 70]
    actions = random_actions(300, 3, p_flap=0.09)
    lines = trace(flapai_bin, actions, gaps=gaps)
    env = flapai.FlappyBirdEnv(observation="state")
    obs, _ = env.reset(seed=9, options={"gaps": gaps})
    assert obs[3] == 60
    for line, a in zip(lines, actions):
        s, *_ = env.step(int(a))
        assert (s[0], s[2]) == (line["y"], line["x_diff"])
    # Without options the next reset goes back to the random course of seed 9.
    back, _ = env.reset()
    fresh = flapai.FlappyBirdEnv(observation="state")
    fresh.reset(seed=9)
    np.testing.assert_array_equal(back, fresh.reset()[0])


def test_a_course_that_runs_out_truncates():
    env = flapai.FlappyBirdEnv(max_score=None)
    env.reset(options={"gaps": [100, 100, 100]})
    hover = [1 if i % 19 == 0 else 0 for i in range(5000)]
    for a in hover:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    assert trunc or term


def test_limits_truncate():
    env = flapai.FlappyBirdEnv(max_steps=10)
    env.reset(seed=0)
    flags = [env.step(0)[2:4] for _ in range(10)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_rewards_and_render():
    env = flapai.FlappyBirdEnv(rewards={"alive": 0.1, "death": -1.0}, render_mode="rgb_array")
    env.reset(seed=0)
    _, r, *_ = env.step(0)
    assert r == pytest.approx(0.1)
    while True:
        _, r, term, _, _ = env.step(0)
        if term:
            break
    assert r == -1.0
    picture = env.render()
    assert picture.shape == (512, 288, 3) and picture.dtype == np.uint8
    assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 5


def test_frames_stack_oldest_first():
    env = flapai.FlappyBirdEnv(observation="frames", frame_stack=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 80, 80) and obs.dtype == np.uint8
    assert (obs[0] == obs[1]).all() and (obs[1] == obs[2]).all()
    new, *_ = env.step(1)
    np.testing.assert_array_equal(new[:2], obs[1:])
    assert not np.array_equal(new[2], obs[2])
    single = flapai.FlappyBirdEnv(observation="frames")
    single.reset(seed=0)
    np.testing.assert_array_equal(single.step(1)[0][0], new[2])


def test_features_stay_in_their_space():
    for physics in ("ple", "classic"):
        for observation in ("features", "state"):
            env = flapai.FlappyBirdEnv(physics=physics, observation=observation)
            space = env.observation_space
            obs, _ = env.reset(seed=1)
            for a in random_actions(20000, 2, p_flap=0.12):
                assert space.contains(obs), obs
                obs, _, term, trunc, _ = env.step(int(a))
                if term or trunc:
                    obs, _ = env.reset()


@pytest.mark.parametrize("observation,k", [("features", 1), ("frames", 2)])
@pytest.mark.parametrize("skip", [2, 3])
def test_a_step_plays_its_frame_skips_frames(observation, k, skip):
    # One step of a skipping env is `skip` steps of an env that plays every frame, with the
    # same action: the rewards summed, the last frame's observation, the same ends and score.
    skipping = flapai.FlappyBirdEnv(observation=observation, frame_stack=k, frame_skip=skip)
    every = flapai.FlappyBirdEnv(observation="features" if k == 1 else "frames")
    obs, _ = skipping.reset(seed=7)
    one, _ = every.reset(seed=7)
    steps = 0
    for a in random_actions(2000, 3, p_flap=0.25):
        obs, r, term, trunc, info = skipping.step(int(a))
        total = 0.0
        for _ in range(skip):
            one, r1, term1, trunc1, info1 = every.step(int(a))
            total += r1
            if term1 or trunc1:
                break
        steps += 1
        assert r == pytest.approx(total)
        assert (term, trunc, info["score"]) == (term1, trunc1, info1["score"])
        np.testing.assert_array_equal(obs[-1] if k > 1 else obs, one[0] if k > 1 else one)
        if term or trunc:
            break
    assert term and steps > 10 and skipping.unwrapped._sim.steps == steps


def test_a_skipping_env_counts_max_steps_in_steps():
    # Ten steps of three frames: truncated at the tenth step, after the thirtieth frame.
    actions = [1, 0, 0, 0] * 3
    env = flapai.FlappyBirdEnv(max_steps=10, frame_skip=3)
    env.reset(seed=0)
    out = [env.step(a) for a in actions[:10]]
    assert out[-1][2:4] == (False, True) and all(o[2:4] == (False, False) for o in out[:-1])
    every = flapai.FlappyBirdEnv()
    every.reset(seed=0)
    for a in actions[:10]:
        for _ in range(3):
            last, _, term, _, _ = every.step(a)
            assert not term
    np.testing.assert_array_equal(out[-1][0], last)


@pytest.mark.parametrize("observation,k", KINDS)
def test_a_skipping_env_passes_gymnasiums_checker(observation, k):
    check_env(flapai.FlappyBirdEnv(observation=observation, frame_stack=k, frame_skip=4))
