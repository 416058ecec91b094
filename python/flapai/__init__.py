"""flapai from Python: Flappy Bird for reinforcement learning, simulated in Rust.

- ``FlappyBirdEnv``: a Gymnasium ``Env`` (registered as ``flapai/FlappyBird-v0``);
- ``FlappyBirdVectorEnv``: a native Gymnasium ``VectorEnv`` over flapai's vectorized envs;
- ``load_policy(path)``: a trained agent (a run folder or an export) that acts on observations.

Actions: 0 = idle, 1 = flap (as flappy-bird-gymnasium). The game is PyGame-Learning-Environment's
FlappyBird (``physics="ple"``, the default) or flappy-bird-gymnasium's (``physics="classic"``),
step for step.
"""

import gymnasium

from ._flapai import __version__
from ._flapai import load_policy as _load_policy
from .env import PAPER_REWARDS, FlappyBirdEnv
from .vector import FlappyBirdVectorEnv

__all__ = ["FlappyBirdEnv", "FlappyBirdVectorEnv", "load_policy", "PAPER_REWARDS", "__version__"]


def load_policy(path, seed=0):
    """The greedy policy of a run folder (its best checkpoint on the validation courses, else its
    newest), an export (``flapai export``), or one checkpoint file in a run folder.

    The policy's ``act(observations)`` gives the greedy actions (0 = idle, 1 = flap) of a batch of
    observations as the env gives them: ``(batch, 3)`` features or ``(batch, 8)`` states for the
    tabular, linear and FFNN agents, ``(batch, k, 80, 80)`` frame stacks for the CNN (its
    ``observation`` and ``frame_stack`` say which env to make). ``seed`` seeds the generator that
    breaks exact ties (unvisited table states) with the run's flap probability.
    """
    import os

    return _load_policy(os.fspath(path), seed)


gymnasium.register(
    id="flapai/FlappyBird-v0",
    entry_point="flapai.env:FlappyBirdEnv",
    vector_entry_point="flapai.vector:FlappyBirdVectorEnv",
)
