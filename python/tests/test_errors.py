"""Bad input from Python raises a Python exception that names it, never a panic."""

import numpy as np
import pytest

import flapai


@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        (dict(physics="pygame"), ValueError, "physics"),
        (dict(observation="pixels"), ValueError, "observation"),
        (dict(observation="frames", frame_stack=0), ValueError, "frame_stack"),
        (dict(observation="features", frame_stack=4), ValueError, "only observation"),
        (dict(frame_stack=1.5), TypeError, "frame_stack"),
        (dict(render_mode="human"), ValueError, "render_mode"),
        (dict(rewards={"alive": 1, "bonus": 3}), ValueError, "unknown keys"),
        (dict(rewards=(1, 2)), ValueError, "three numbers"),
        (dict(rewards=("a", 1, 2)), TypeError, "numbers"),
        (dict(rewards=(float("nan"), 1, 2)), ValueError, "finite"),
        (dict(max_score=0), ValueError, "max_score"),
        (dict(max_steps=-3), ValueError, "max_steps"),
        (dict(max_score="10"), TypeError, "max_score"),
        (dict(frame_skip=0), ValueError, "frame_skip must be 1 to 8"),
        (dict(frame_skip=9), ValueError, "frame_skip must be 1 to 8"),
        (dict(frame_skip=2.0), TypeError, "frame_skip"),
        (dict(frame_skip=True), TypeError, "frame_skip"),
    ],
)
def test_bad_env_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        flapai.FlappyBirdEnv(**kwargs)
    with pytest.raises(error, match=match):
        flapai.FlappyBirdVectorEnv(2, **kwargs)


def test_the_vector_env_refuses_a_frame_skip_and_names_what_plays_one():
    with pytest.raises(ValueError, match=r"SyncVectorEnv over FlappyBirdEnv\(frame_skip=3\)"):
        flapai.FlappyBirdVectorEnv(2, frame_skip=3)
    assert flapai.FlappyBirdVectorEnv(2, frame_skip=1).num_envs == 2


def test_bad_steps_and_resets():
    env = flapai.FlappyBirdEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="0 \\(idle\\) or 1 \\(flap\\)"):
        env.step(2)
    with pytest.raises(TypeError, match="integer"):
        env.step("flap")
    with pytest.raises(TypeError, match="integer"):
        env.step(0.5)
    assert env.step(np.int64(1))[0].shape == (3,)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=2**64)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"gap": [1, 2, 3]})
    with pytest.raises(ValueError, match="at most"):
        env.reset(options={"gaps": [10, 500, 20]})
    with pytest.raises(ValueError, match="non-negative"):
        env.reset(options={"gaps": [10, -5, 20]})
    with pytest.raises(ValueError, match="three of the initial pipes"):
        env.reset(options={"gaps": [10, 20]})
    env.reset(seed=0)
    while not env.step(0)[2]:
        pass
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)
    env.reset()
    env.step(0)


def test_bad_vector_calls():
    with pytest.raises(ValueError, match="num_envs"):
        flapai.FlappyBirdVectorEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        flapai.FlappyBirdVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="threads"):
        flapai.FlappyBirdVectorEnv(2, threads=0)
    venv = flapai.FlappyBirdVectorEnv(4, autoreset_mode="disabled")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="3 actions for 4 envs"):
        venv.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="0 \\(idle\\) or 1 \\(flap\\)"):
        venv.step(np.array([0, 1, 2, 0]))
    with pytest.raises(TypeError, match="integers"):
        venv.step(np.zeros(4, dtype=np.float32))
    with pytest.raises(ValueError, match="one-dimensional"):
        venv.step(np.zeros((4, 1), dtype=np.int64))
    with pytest.raises(ValueError, match="seeds"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.ones(3, dtype=bool)})
    while True:
        _, _, term, _, _ = venv.step(np.zeros(4, dtype=np.int64))
        if term.any():
            break
    with pytest.raises(RuntimeError, match="reset it first"):
        venv.step(np.zeros(4, dtype=np.int64))
    venv.reset(options={"reset_mask": term})
    venv.step(np.zeros(4, dtype=np.int64))


def test_envs_and_policies_work_from_other_threads(pretrained):
    # The classes are Send: a thread other than the one that made them may use them (pyo3's
    # borrow checking refuses two calls at once with an exception, not a crash).
    import threading

    env = flapai.FlappyBirdEnv()
    venv = flapai.FlappyBirdVectorEnv(8)
    policy = flapai.load_policy(pretrained / "ffnn")
    out = {}

    def work():
        obs, _ = env.reset(seed=0)
        out["env"] = env.step(1)[0].shape
        vobs, _ = venv.reset(seed=0)
        out["venv"] = venv.step(policy.act(vobs))[0].shape

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert out == {"env": (3,), "venv": (8, 3)}
