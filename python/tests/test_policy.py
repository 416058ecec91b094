"""The shipped models from Python score what `flapai eval` scores, on the protocol's courses."""

import json
import subprocess

import numpy as np
import pytest

import flapai

PROTOCOL_FIRST_COURSE = 1_000_000_000


def greedy_scores(policy, courses, max_score, first=PROTOCOL_FIRST_COURSE):
    """One episode per course (seeds first..first+courses-1), all at once, as `flapai eval`
    plays them: one batched decision per step over the games still running."""
    venv = flapai.FlappyBirdVectorEnv(
        courses,
        observation=policy.observation,
        frame_stack=policy.frame_stack,
        max_score=max_score,
        autoreset_mode="disabled",
    )
    obs, _ = venv.reset(seed=first)
    live = np.ones(courses, dtype=bool)
    scores = np.zeros(courses, dtype=np.int64)
    actions = np.zeros(courses, dtype=np.int64)
    seeds = np.arange(first, first + courses, dtype=np.uint64)
    policy.forget_courses()
    while live.any():
        # Exact ties (the CNN has some) are broken by each course's own generator, as flapai
        # eval breaks them.
        actions[live] = policy.act(obs[live], courses=seeds[live])
        obs, _, term, trunc, info = venv.step(actions)
        ended = live & (term | trunc)
        scores[ended] = info["score"][ended]
        live &= ~ended
        if (term | trunc).any():
            # Ended games are reset only to keep the batch steppable; their moves are ignored.
            obs, _ = venv.reset(options={"reset_mask": term | trunc})
    return scores


def cli_eval(flapai_bin, path, episodes, max_score):
    out = subprocess.run(
        [flapai_bin, "eval", str(path), "--episodes", str(episodes), "--max-score",
         str(max_score), "--json"],
        check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out)


@pytest.mark.parametrize(
    "model,episodes,max_score",
    # The FFNN over the whole protocol (100 courses, cap 10,000); the CNN over its first 20
    # courses at cap 1000 (the whole protocol takes minutes of CNN inference on two cores).
    [("ffnn", 100, 10_000), ("cnn", 20, 1000)],
)
def test_shipped_models_score_as_flapai_eval(flapai_bin, pretrained, model, episodes, max_score):
    policy = flapai.load_policy(pretrained / model)
    assert (policy.agent, policy.frame_skip) == (model, 1)
    report = cli_eval(flapai_bin, pretrained / model, episodes, max_score)
    scores = greedy_scores(policy, episodes, max_score)
    assert scores.tolist() == report["scores"]
    assert scores.mean() == pytest.approx(report["mean"])


def test_a_cnn_on_pooled_frames_plays_as_flapai_eval(flapai_bin, tmp_path):
    # The checkpoint's config says the pool: the policy builds the same smaller network and
    # takes the same 80 x 80 frames.
    run = tmp_path / "pooled"
    subprocess.run(
        [flapai_bin, "train", "--agent", "cnn", "--frame-pool", "2", "--episodes", "30",
         "--learning-starts", "200", "--quiet", "--run-dir", str(run)],
        check=True, capture_output=True,
    )
    policy = flapai.load_policy(run)
    assert (policy.agent, policy.observation) == ("cnn", "frames")
    report = cli_eval(flapai_bin, run, 20, 20)
    assert greedy_scores(policy, 20, 20).tolist() == report["scores"]


def test_tabular_policy_and_its_observations(flapai_bin, tmp_path):
    run = tmp_path / "q"
    subprocess.run(
        [flapai_bin, "train", "--agent", "qlearning", "--episodes", "300", "--quiet",
         "--run-dir", str(run)],
        check=True, capture_output=True,
    )
    policy = flapai.load_policy(run)
    assert (policy.agent, policy.observation) == ("qlearning", "features")
    report = cli_eval(flapai_bin, run, 30, 50)
    # Ties (unvisited states) broken by each course's generator: flapai eval's games exactly.
    assert greedy_scores(policy, 30, 50).tolist() == report["scores"]
    env = flapai.FlappyBirdEnv(observation="state")
    obs, _ = env.reset(seed=0)
    feats = flapai.FlappyBirdEnv()
    f, _ = feats.reset(seed=0)
    np.testing.assert_array_equal(policy.q_values(obs[None]), policy.q_values(f[None]))


def test_lookahead_table_reads_states(flapai_bin, tmp_path):
    # --preset solved's table also sees whether the gap after the next pipe is far higher or
    # lower: it needs the env's "state" observations, and from them plays flapai eval's games.
    run = tmp_path / "solved"
    subprocess.run(
        [flapai_bin, "train", "--preset", "solved", "--episodes", "3000", "--quiet",
         "--run-dir", str(run)],
        check=True, capture_output=True,
    )
    policy = flapai.load_policy(run)
    assert (policy.agent, policy.observation) == ("qlearning", "state")
    report = cli_eval(flapai_bin, run, 30, 200)
    assert max(report["scores"]) > 20, report["scores"]
    assert greedy_scores(policy, 30, 200).tolist() == report["scores"]
    with pytest.raises(ValueError, match='observation="state"'):
        policy.act(np.zeros((2, 3), dtype=np.float32))


def test_policy_refuses_the_wrong_observations(pretrained):
    ffnn = flapai.load_policy(pretrained / "ffnn")
    cnn = flapai.load_policy(pretrained / "cnn")
    with pytest.raises(ValueError, match="features"):
        ffnn.act(np.zeros((4, 5), dtype=np.float32))
    with pytest.raises(TypeError, match="numpy array"):
        ffnn.act([[1.0, 2.0, 3.0]])
    with pytest.raises(TypeError, match="uint8"):
        cnn.act(np.zeros((1, cnn.frame_stack, 80, 80), dtype=np.float32))
    with pytest.raises(ValueError, match="stacks of"):
        cnn.act(np.zeros((1, cnn.frame_stack + 1, 80, 80), dtype=np.uint8))
    one = ffnn.act(np.float32([100.0, 20.0, 1.0]))
    assert one.shape == (1,) and one[0] in (0, 1)


def test_load_policy_errors(tmp_path, pretrained):
    with pytest.raises(FileNotFoundError, match="no such run folder"):
        flapai.load_policy(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises((ValueError, FileNotFoundError), match="config.json"):
        flapai.load_policy(tmp_path / "empty")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text("{not json")
    with pytest.raises(ValueError):
        flapai.load_policy(bad)


def single_env_scores(policy, courses, max_score, first=PROTOCOL_FIRST_COURSE):
    """`greedy_scores` played one course at a time in the single env, at the policy's frame
    skip."""
    env = flapai.FlappyBirdEnv(
        observation=policy.observation,
        frame_stack=policy.frame_stack,
        max_score=max_score,
        frame_skip=policy.frame_skip,
    )
    policy.forget_courses()
    scores = []
    for course in range(first, first + courses):
        obs, _ = env.reset(seed=course)
        while True:
            action = policy.act(obs[None], courses=np.uint64([course]))[0]
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        scores.append(info["score"])
    return scores


def test_a_frame_skipping_policy_plays_its_runs_games(flapai_bin, tmp_path):
    # A run that decided every third frame: its policy says so, and in an env that skips as
    # many it plays flapai eval's games (eval plays the run's frame skip).
    run = tmp_path / "skip"
    subprocess.run(
        [flapai_bin, "train", "--agent", "qlearning", "--episodes", "300", "--frame-skip", "3",
         "--quiet", "--run-dir", str(run)],
        check=True, capture_output=True,
    )
    policy = flapai.load_policy(run)
    assert (policy.agent, policy.frame_skip) == ("qlearning", 3)
    report = cli_eval(flapai_bin, run, 20, 50)
    assert single_env_scores(policy, 20, 50) == report["scores"]
