"""The native vector env against Gymnasium's own SyncVectorEnv of single envs, every mode."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import flapai

MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]


def assert_same(a, b):
    assert type(a) is type(b) or isinstance(a, np.ndarray)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("observation,k", [("features", 1), ("state", 1), ("frames", 2)])
def test_equals_single_envs_step_for_step(mode, observation, k):
    n = 6
    kwargs = dict(observation=observation, frame_stack=k, max_score=2, max_steps=400)
    native = flapai.FlappyBirdVectorEnv(n, autoreset_mode=mode, threads=2, **kwargs)
    sync = SyncVectorEnv(
        [lambda: flapai.FlappyBirdEnv(**kwargs) for _ in range(n)], autoreset_mode=mode
    )
    assert native.single_observation_space == sync.single_observation_space
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space
    o1, i1 = native.reset(seed=42)
    o2, i2 = sync.reset(seed=42)
    assert_same(o1, o2)
    rng = np.random.default_rng(0)
    ended = 0
    for t in range(600):
        actions = (rng.random(n) < 0.09).astype(np.int64)
        if mode == AutoresetMode.DISABLED and t > 0:
            done = term1 | trunc1
            if done.any():
                o1, _ = native.reset(options={"reset_mask": done})
                o2, _ = sync.reset(options={"reset_mask": done})
                assert_same(o1, o2)
        o1, r1, term1, trunc1, i1 = native.step(actions)
        o2, r2, term2, trunc2, i2 = sync.step(actions)
        assert_same(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(term1, term2)
        np.testing.assert_array_equal(trunc1, trunc2)
        for key in ("score", "_score"):
            assert i1[key].dtype == i2[key].dtype
            np.testing.assert_array_equal(i1[key], i2[key])
        if mode == AutoresetMode.SAME_STEP and "final_obs" in i2:
            np.testing.assert_array_equal(i1["_final_obs"], i2["_final_obs"])
            np.testing.assert_array_equal(i1["_final_info"], i2["_final_info"])
            for j in np.flatnonzero(i2["_final_obs"]):
                np.testing.assert_array_equal(i1["final_obs"][j], i2["final_obs"][j])
            for key in ("score", "_score"):
                np.testing.assert_array_equal(i1["final_info"][key], i2["final_info"][key])
        ended += int((term1 | trunc1).sum())
    assert ended > n, f"autoreset exercised: {ended} episodes ended"


def test_make_vec_and_make():
    venv = gymnasium.make_vec(
        "flapai/FlappyBird-v0", num_envs=8, vectorization_mode="vector_entry_point"
    )
    assert isinstance(venv.unwrapped, flapai.FlappyBirdVectorEnv)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (8, 3) and obs.dtype == np.float32
    obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert r.shape == (8,) and term.dtype == np.bool_
    env = gymnasium.make("flapai/FlappyBird-v0", observation="frames", frame_stack=4)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 80, 80)


def test_same_seed_same_episodes():
    def run():
        venv = flapai.FlappyBirdVectorEnv(64, observation="state")
        venv.reset(seed=7)
        rng = np.random.default_rng(1)
        out = []
        for _ in range(200):
            obs, r, term, trunc, _ = venv.step((rng.random(64) < 0.1).astype(np.int64))
            out.append((obs.copy(), r.copy(), term.copy()))
        return out

    for a, b in zip(run(), run(), strict=True):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_render_each_env():
    venv = flapai.FlappyBirdVectorEnv(3, render_mode="rgb_array")
    venv.reset(seed=0)
    pictures = venv.render()
    assert len(pictures) == 3 and pictures[0].shape == (512, 288, 3)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasiums_own_vector_envs_of_the_env(mode):
    venv = gymnasium.make_vec("flapai/FlappyBird-v0", num_envs=2, vectorization_mode=mode)
    native = flapai.FlappyBirdVectorEnv(2)
    try:
        a, _ = venv.reset(seed=3)
        b, _ = native.reset(seed=3)
        np.testing.assert_array_equal(a, b)
        for t in range(50):
            actions = np.array([t % 7 == 0, t % 5 == 0], dtype=np.int64)
            a, *_ = venv.step(actions)
            b, *_ = native.step(actions)
            np.testing.assert_array_equal(a, b)
    finally:
        venv.close()
