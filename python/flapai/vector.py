"""``FlappyBirdVectorEnv``: N games stepped together in Rust, a native Gymnasium ``VectorEnv``."""

import numpy as np
import gymnasium
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _flapai
from .env import (
    _optional_positive,
    check_frame_skip,
    check_render_and_stack,
    check_seed,
    observation_space,
    rewards_tuple,
)

_MODES = {
    AutoresetMode.NEXT_STEP: "next_step",
    AutoresetMode.SAME_STEP: "same_step",
    AutoresetMode.DISABLED: "disabled",
}


def _autoreset_mode(mode):
    if isinstance(mode, AutoresetMode):
        return mode
    for m, name in _MODES.items():
        if mode in (name, m.value):
            return m
    raise ValueError(
        f"autoreset_mode must be an AutoresetMode or one of {sorted(_MODES.values())}, "
        f"not {mode!r}"
    )


class FlappyBirdVectorEnv(VectorEnv):
    """``num_envs`` games of ``FlappyBirdEnv`` (same arguments), stepped in Rust on every core
    when the batch is large (or on ``threads`` threads): actions in as one numpy array,
    observations, rewards and flags out as numpy arrays, no Python object per env.

    ``reset(seed=s)`` gives env ``i`` the course of seed ``s + i`` (a list gives one seed per
    env), as Gymnasium's ``SyncVectorEnv`` does. ``autoreset_mode`` is Gymnasium's: next-step
    (the default: the step after an episode ends resets that env, ignores its action and returns
    reward 0), same-step (the step that ends it resets it at once; ``infos["final_obs"]`` and
    ``infos["final_info"]`` hold what ended it) or disabled (``reset(options={"reset_mask":
    mask})`` resets the envs that ``mask`` marks). ``infos["score"]`` is each env's pipes passed.

    Its games play every frame (``frame_skip=1``, the only value it takes): for a frame skip,
    Gymnasium's ``SyncVectorEnv`` over ``FlappyBirdEnv(frame_skip=k)`` steps the same games.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs=1,
        physics="ple",
        observation="features",
        frame_stack=1,
        render_mode=None,
        rewards=None,
        max_score=None,
        max_steps=None,
        autoreset_mode=AutoresetMode.NEXT_STEP,
        threads=None,
        frame_skip=1,
    ):
        if check_frame_skip(frame_skip) != 1:
            raise ValueError(
                f"FlappyBirdVectorEnv plays every frame, not frame_skip={frame_skip}: "
                f"gymnasium.vector.SyncVectorEnv over FlappyBirdEnv(frame_skip={frame_skip}) "
                "plays those games"
            )
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise TypeError(f"num_envs must be an integer, not {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, not {num_envs}")
        self.frame_stack = check_render_and_stack(render_mode, frame_stack)
        mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.observation = observation
        self.rewards = rewards_tuple(rewards)
        self._sim = _flapai.VecSim(
            self.num_envs,
            physics,
            observation,
            self.frame_stack,
            self.rewards,
            _optional_positive("max_score", max_score),
            _optional_positive("max_steps", max_steps),
            _MODES[mode],
            0,
            _optional_positive("threads", threads),
        )
        self.single_observation_space = observation_space(observation, self.frame_stack)
        self.single_action_space = spaces.Discrete(2)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._seeded = False
        self._all = np.ones(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        seeds = None
        if seed is not None:
            if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
                seeds = [int(seed) + i for i in range(self.num_envs)]
            else:
                seeds = list(seed)
                if len(seeds) != self.num_envs:
                    raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs")
            try:
                seeds = [None if s is None else check_seed(s) for s in seeds]
            except TypeError as e:
                raise ValueError(str(e)) from None
        super().reset(seed=seed if seeds is None else seeds[0])
        mask = None
        if options:
            unknown = set(options) - {"reset_mask"}
            if unknown:
                raise ValueError(
                    f"unknown reset options {sorted(unknown)}: the one option is reset_mask"
                )
            mask = options.get("reset_mask")
            if mask is not None:
                mask = np.asarray(mask)
                if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                    raise ValueError(
                        f"reset_mask must be a bool array of shape ({self.num_envs},), not "
                        f"{mask.dtype} {mask.shape}"
                    )
        if seeds is None and not self._seeded:
            # Seeded once, from Gymnasium's generator; later resets go on with each stream.
            base = int(self.np_random.integers(2**62))
            seeds = [base + i for i in range(self.num_envs)]
        if seeds is not None:
            self._seeded = True
        obs = self._sim.reset(seeds, mask)
        return obs, self._info()

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.dtype != np.int64:
            if not np.issubdtype(actions.dtype, np.integer):
                raise TypeError(f"actions must be integers (0 idle, 1 flap), not {actions.dtype}")
            actions = actions.astype(np.int64)
        if actions.ndim != 1:
            raise ValueError(f"actions must be one-dimensional (num_envs,), not {actions.shape}")
        obs, rewards, terminations, truncations = self._sim.step(actions)
        infos = self._info()
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            ended = self._sim.ended()
            if ended:
                # As Gymnasium's SyncVectorEnv lays them out.
                final_obs = np.full(self.num_envs, None, dtype=object)
                final_scores = np.zeros(self.num_envs, dtype=np.int64)
                mask = np.zeros(self.num_envs, dtype=bool)
                for env, score, _, _ in ended:
                    final_obs[env] = self._sim.final_observation(env)
                    final_scores[env] = score
                    mask[env] = True
                infos["final_obs"], infos["_final_obs"] = final_obs, mask
                infos["final_info"] = {"score": final_scores, "_score": mask}
                infos["_final_info"] = mask
        return obs, rewards, terminations, truncations, infos

    def _info(self):
        return {"score": self._sim.scores(), "_score": self._all}

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn(
                'render() without a render_mode: make the env with render_mode="rgb_array"'
            )
            return None
        return tuple(self._sim.render(i) for i in range(self.num_envs))
