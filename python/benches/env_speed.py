"""flapai from Python: env steps per second, one JSON line on stdout.

Cases (each timed for --seconds, a random policy flapping with probability 0.1, actions drawn
before timing; resets inside the timed loop):

  env_raw        FlappyBirdEnv, features, env.step(a) in a Python loop
  env_make       gymnasium.make("flapai/FlappyBird-v0"): the same behind Gymnasium's default
                 wrappers (what flappy-bird-gymnasium's `headless_make` measures)
  vec_features   FlappyBirdVectorEnv(--vec-envs, features): env steps per second
  vec_frames     FlappyBirdVectorEnv(--frame-envs, frames): 80 x 80 frames per second
  call_noop      one call of a Rust method that does nothing (the boundary's cost)

Compare with flappy-bird-gymnasium in the same window: ../shared/reference/env_speed.py.
"""

import argparse
import json
import os
import time

import gymnasium
import numpy as np

import flapai
from flapai import _flapai


def timed(seconds, body):
    """Runs body() (which returns the work it did) until `seconds` pass; work per second."""
    work = 0
    t0 = time.perf_counter()
    deadline = t0 + seconds
    while time.perf_counter() < deadline:
        work += body()
    return work / (time.perf_counter() - t0)


def single(env, seconds, seed):
    actions = (np.random.default_rng(seed).random(1 << 16) < 0.1).astype(np.int64).tolist()
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    state = {"k": 0}

    def body(chunk=4096):
        k = state["k"]
        for _ in range(chunk):
            _, _, term, trunc, _ = step(actions[k & 0xFFFF])
            k += 1
            if term or trunc:
                reset()
        state["k"] = k
        return chunk

    return timed(seconds, body)


def vector(n, observation, seconds, seed, threads):
    venv = flapai.FlappyBirdVectorEnv(n, observation=observation, threads=threads)
    venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    batches = [(rng.random(n) < 0.1).astype(np.int64) for _ in range(64)]
    state = {"k": 0}

    def body(chunk=16):
        k = state["k"]
        for _ in range(chunk):
            venv.step(batches[k & 63])
            k += 1
        state["k"] = k
        return chunk * n

    return timed(seconds, body)


def noop(seconds):
    sim = _flapai.Sim("ple", "features", 1, (0.5, 5.0, -1000.0), None, None, 0)
    call = sim.noop

    def body(chunk=100_000):
        for _ in range(chunk):
            call()
        return chunk

    return 1e9 / timed(seconds, body)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--vec-envs", type=int, default=4096)
    ap.add_argument("--frame-envs", type=int, default=64)
    ap.add_argument("--threads", type=int, default=None, help="vector env threads (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    s = args.seconds
    result = {
        "flapai": flapai.__version__,
        "cpus": os.cpu_count(),
        "seconds_per_case": s,
        "env_raw_steps_per_s": round(single(flapai.FlappyBirdEnv(), s, args.seed)),
        "env_make_steps_per_s": round(
            single(gymnasium.make("flapai/FlappyBird-v0"), s, args.seed)
        ),
        "vec_envs": args.vec_envs,
        "vec_features_steps_per_s": round(
            vector(args.vec_envs, "features", s, args.seed, args.threads)
        ),
        "frame_envs": args.frame_envs,
        "vec_frames_per_s": round(vector(args.frame_envs, "frames", s, args.seed, args.threads)),
        "call_noop_ns": round(noop(s), 1),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
