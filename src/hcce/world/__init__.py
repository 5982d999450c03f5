"""The robot world (docs/model.md §4): a two-wheeled robot with 24 sensors in a T-maze, running the
delayed-response protocol; it takes wheel speeds and gives sensor readings, reward and events.
It knows nothing of the neural model or of evolution.

Functional API (gymnax style, pure, ``vmap``/``lax.scan`` friendly)::

    cfg = WorldConfig()
    params = make_params(cfg, "os")
    obs, state = reset(lifetime_key, params, cfg)
    obs, state, reward, done, info = step(step_key(lifetime_key, t), state, action, params, cfg)

:func:`reset_batch`/:func:`step_batch` run B robots; :func:`register_envs` registers the
Gymnasium env ``hcce/TMaze-v0`` (needs the ``gym`` extra). See ``docs/world.md``.
"""

from hcce.world.config import MazeConfig, RobotConfig, SensorConfig, WorldConfig
from hcce.world.env import (
    DEFAULT_CONFIG,
    N_OBS,
    ActionError,
    EnvState,
    observe,
    reset,
    reset_batch,
    step,
    step_batch,
)
from hcce.world.maze import LEFT, RIGHT, MazeGeometry, build_maze
from hcce.world.protocol import (
    ANY,
    BOTH,
    DELAY,
    NO_CHOICE,
    OS,
    PARKED,
    PHASE_NAMES,
    RESPONSE,
    REWARD,
    SAMPLE,
    SS,
    STRATEGIES,
    EnvParams,
    correct_side,
    make_params,
    step_key,
    strategy_schedule,
)
from hcce.world.scripted import braitenberg_policy, drive_to_arm, oracle_policy, rollout

ENV_ID = "hcce/TMaze-v0"


def register_envs() -> None:
    """Register ``hcce/TMaze-v0`` with Gymnasium (idempotent; imports gymnasium)."""
    from hcce.world.gym_env import register

    register()


__all__ = [
    "ANY",
    "BOTH",
    "DEFAULT_CONFIG",
    "DELAY",
    "ENV_ID",
    "LEFT",
    "NO_CHOICE",
    "N_OBS",
    "OS",
    "PARKED",
    "PHASE_NAMES",
    "RESPONSE",
    "REWARD",
    "RIGHT",
    "SAMPLE",
    "SS",
    "STRATEGIES",
    "ActionError",
    "EnvParams",
    "EnvState",
    "MazeConfig",
    "MazeGeometry",
    "RobotConfig",
    "SensorConfig",
    "WorldConfig",
    "braitenberg_policy",
    "build_maze",
    "correct_side",
    "drive_to_arm",
    "make_params",
    "observe",
    "oracle_policy",
    "register_envs",
    "reset",
    "reset_batch",
    "rollout",
    "step",
    "step_batch",
    "step_key",
    "strategy_schedule",
]
