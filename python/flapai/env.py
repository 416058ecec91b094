"""``FlappyBirdEnv``: one game as a Gymnasium ``Env``."""

import numpy as np
import gymnasium
from gymnasium import spaces

from . import _flapai

# The paper's rewards (section 5.2), flapai's defaults: +0.5 per frame alive, +5 for a frame that
# passes a pipe (instead of the 0.5), -1000 on death.
PAPER_REWARDS = {"alive": 0.5, "pipe": 5.0, "death": -1000.0}

OBSERVATIONS = ("features", "state", "frames")

# Bounds of the observations, loose but true for both physics: distances and heights are pixels of
# the 288 x 512 screen (a pipe is at most about 400 px ahead, the bird between 48 px above the
# screen and the ground), velocities pixels per frame (flap -9, fall at most 10).
FEATURES_LOW = np.array([-1024.0, -1024.0, -64.0], dtype=np.float32)
FEATURES_HIGH = np.array([1024.0, 1024.0, 64.0], dtype=np.float32)
STATE_LOW = np.array([-1024.0, -64.0] + [-1024.0] * 6, dtype=np.float64)
STATE_HIGH = np.array([1024.0, 64.0] + [1024.0] * 6, dtype=np.float64)


def rewards_tuple(rewards):
    """(alive, pipe, death) of a dict with those keys, a 3-sequence, or None (the paper's)."""
    if rewards is None:
        rewards = PAPER_REWARDS
    if isinstance(rewards, dict):
        unknown = set(rewards) - set(PAPER_REWARDS)
        if unknown:
            raise ValueError(
                f"rewards has unknown keys {sorted(unknown)}: use alive, pipe and death"
            )
        merged = {**PAPER_REWARDS, **rewards}
        values = (merged["alive"], merged["pipe"], merged["death"])
    else:
        try:
            values = tuple(rewards)
        except TypeError:
            raise TypeError(
                "rewards must be a dict {alive, pipe, death} or a sequence of three numbers, "
                f"not {type(rewards).__name__}"
            ) from None
        if len(values) != 3:
            raise ValueError(f"rewards needs three numbers (alive, pipe, death), not {len(values)}")
    try:
        return tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise TypeError(f"rewards must be numbers, not {values!r}") from None


def observation_space(observation, frame_stack):
    if observation == "features":
        return spaces.Box(FEATURES_LOW, FEATURES_HIGH, dtype=np.float32)
    if observation == "state":
        return spaces.Box(STATE_LOW, STATE_HIGH, dtype=np.float64)
    if observation == "frames":
        side = _flapai.FRAME_SIDE
        return spaces.Box(0, 255, shape=(frame_stack, side, side), dtype=np.uint8)
    raise ValueError(f"observation must be one of {OBSERVATIONS}, not {observation!r}")


def check_render_and_stack(render_mode, frame_stack):
    """The render mode and frame stack of both envs' constructors, checked; the stack as an int."""
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f'render_mode must be None or "rgb_array", not {render_mode!r}')
    if isinstance(frame_stack, bool) or not isinstance(frame_stack, (int, np.integer)):
        raise TypeError(f"frame_stack must be an integer, not {frame_stack!r}")
    return int(frame_stack)


def check_seed(seed):
    """A seed as an int in [0, 2**64), or the error that names it."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, not {seed!r}")
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed must be in [0, 2**64), not {seed}")
    return int(seed)


def check_frame_skip(frame_skip):
    """A frame skip as an int from 1 to ``MAX_FRAME_SKIP``, or the error that names it."""
    if isinstance(frame_skip, bool) or not isinstance(frame_skip, (int, np.integer)):
        raise TypeError(f"frame_skip must be an integer, not {frame_skip!r}")
    if not 1 <= frame_skip <= _flapai.MAX_FRAME_SKIP:
        raise ValueError(
            f"frame_skip must be 1 to {_flapai.MAX_FRAME_SKIP} frames a step, not {frame_skip}"
        )
    return int(frame_skip)


def _optional_positive(name, value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be a positive integer or None, not {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be a positive integer or None, not {value}")
    return int(value)


class FlappyBirdEnv(gymnasium.Env):
    """Flappy Bird, simulated by flapai (step for step PLE's FlappyBird, or flappy-bird-gymnasium's
    with ``physics="classic"``).

    Observations (``observation=``):

    - ``"features"``: the paper's three, float32, unscaled: ``x_diff`` (px from the bird to the
      next pipe's right edge), ``y_diff`` (px from the bird to the bottom of the next gap),
      ``y_vel`` (px per frame, down positive), as ``flapai trace`` prints them;
    - ``"state"``: PLE's ``getGameState()``, float64: player_y, player_vel, then for the next pipe
      and the one after it: distance to the player, gap top y, gap bottom y;
    - ``"frames"``: the ``frame_stack`` newest preprocessed 80 x 80 frames, uint8, oldest first
      (the CNN's input).

    Actions: 0 = idle, 1 = flap. A step plays ``frame_skip`` frames with its action (PLE's
    ``frame_skip``, the command line's ``--frame-skip``; default 1, every frame), fewer if the
    episode ends first; its reward is the sum of its frames' and its observation the last frame's
    (a frame stack holds one frame a step). ``max_steps`` counts steps. Rewards: a dict
    ``{"alive", "pipe", "death"}`` or a 3-sequence (default the paper's, ``PAPER_REWARDS``). An episode is terminated by a death and truncated
    when the score reaches ``max_score`` or after ``max_steps`` steps. ``info["score"]`` is the
    pipes passed. ``reset(seed=s)`` plays the course of seed ``s``, the same as the command line's
    env on that seed; ``reset(options={"gaps": [...]})`` plays the given gap tops (the first three
    are the initial pipes'; the episode is truncated if they run out), as ``flapai trace --gaps``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        physics="ple",
        observation="features",
        frame_stack=1,
        render_mode=None,
        rewards=None,
        max_score=None,
        max_steps=None,
        frame_skip=1,
    ):
        self.frame_stack = check_render_and_stack(render_mode, frame_stack)
        self.render_mode = render_mode
        self.physics = physics
        self.observation = observation
        self.rewards = rewards_tuple(rewards)
        max_score = _optional_positive("max_score", max_score)
        max_steps = _optional_positive("max_steps", max_steps)
        self.frame_skip = check_frame_skip(frame_skip)
        self._sim = _flapai.Sim(
            physics,
            observation,
            self.frame_stack,
            self.rewards,
            max_score,
            max_steps,
            0,
            self.frame_skip,
        )
        self.observation_space = observation_space(observation, self.frame_stack)
        self.action_space = spaces.Discrete(2)
        self._seeded = False
        # The step is the Rust class's own method: one call across the boundary per step.
        self.step = self._sim.step

    def step(self, action):  # noqa: F811 (replaced per instance by the Rust method in __init__)
        return self._sim.step(action)

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            seed = check_seed(seed)
        super().reset(seed=seed)
        gaps = None
        if options:
            unknown = set(options) - {"gaps"}
            if unknown:
                raise ValueError(f"unknown reset options {sorted(unknown)}: the one option is gaps")
            gaps = options.get("gaps")
            if gaps is not None:
                gaps = [_gap(i, g) for i, g in enumerate(gaps)]
        if seed is None and not self._seeded:
            # Seeded once, from Gymnasium's generator, then the course goes on with its stream.
            seed = int(self.np_random.integers(2**63))
        if seed is not None:
            self._seeded = True
        return self._sim.reset(seed, gaps)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn(
                'render() without a render_mode: make the env with render_mode="rgb_array"'
            )
            return None
        return self._sim.render()

    @property
    def score(self):
        """Pipes passed in this episode."""
        return self._sim.score


def _gap(i, g):
    if isinstance(g, bool) or not isinstance(g, (int, np.integer)):
        raise TypeError(f"gap {i + 1} is {g!r}: gap tops are integers (px)")
    if g < 0:
        raise ValueError(f"gap {i + 1} is {g}: gap tops are non-negative (px)")
    return int(g)
