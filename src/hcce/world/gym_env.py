"""The Gymnasium env ``hcce/TMaze-v0`` on top of the functional env (docs/model.md §4).

Gymnasium is an optional dependency (the ``gym`` extra) and is imported lazily: the class is
built by :func:`make_tmaze_env_class` on first use, and ``hcce.world.gym_env:TMazeEnv`` (the
registered entry point) resolves through the module ``__getattr__``.

- Observation: ``Box(0, 1, (24,), float32)``, the readings distance[8], light[8], reward[8].
- Action: ``Box(-1, 1, (2,), float32)``, the left and right wheel speeds as fractions of
  ``v_max`` (normalised, as Gymnasium recommends); the functional env takes m/s.
- An episode is one lifetime (2·T·M steps); ``terminated`` is True after its last step.
- ``reset(seed=..., options={"strategy": "ss" | "os" | "any" | [one per pair],
  "lifetime_key": key})``: without ``lifetime_key`` the lifetime key is drawn from the env's
  seeded generator. Step ``t`` uses ``step_key(lifetime_key, t)``, so a given lifetime key gives
  exactly the closed loop's numbers.
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import jax
import numpy as np

from hcce.world import protocol as P
from hcce.world.config import WorldConfig
from hcce.world.env import DEFAULT_CONFIG, EnvState, reset, step

ENV_ID = "hcce/TMaze-v0"
ENTRY_POINT = "hcce.world.gym_env:TMazeEnv"


@functools.partial(jax.jit, static_argnames="config")
def _reset(key: jax.Array, params: P.EnvParams, config: WorldConfig):
    return reset(key, params, config)


@functools.partial(jax.jit, static_argnames="config")
def _step(key: jax.Array, state: EnvState, action: jax.Array, params: P.EnvParams, config):
    action = action * config.robot.v_max  # normalised -> m/s
    return step(P.step_key(key, state.t), state, action, params, config)


def _to_python(info: dict[str, jax.Array]) -> dict[str, Any]:
    out = {}
    for name, value in info.items():
        arr = np.asarray(value)
        out[name] = arr.copy() if arr.ndim else arr.item()
    return out


@functools.cache
def make_tmaze_env_class() -> type:
    """Build (once) the ``gymnasium.Env`` subclass; imports gymnasium."""
    import gymnasium as gym
    from gymnasium import spaces

    class TMazeEnv(gym.Env):
        """The T-maze delayed-response task; one episode is one lifetime (see module doc)."""

        metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

        def __init__(
            self,
            render_mode: str | None = None,
            config: WorldConfig = DEFAULT_CONFIG,
            strategy: str | list[str] = "ss",
        ) -> None:
            if render_mode is not None and render_mode not in self.metadata["render_modes"]:
                raise ValueError(f"unknown render_mode {render_mode!r}; use 'rgb_array'")
            self.render_mode = render_mode
            self.config = config
            self._strategy = strategy
            P.strategy_schedule(strategy, config)  # fail now on a bad name
            self.observation_space = spaces.Box(0.0, 1.0, (24,), np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
            self._key = self._state = self._params = None

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            super().reset(seed=seed)
            options = dict(options or {})
            strategy = options.pop("strategy", self._strategy)
            key = options.pop("lifetime_key", None)
            if options:
                raise ValueError(f"unknown reset options {sorted(options)}")
            if key is None:
                key = jax.random.key(int(self.np_random.integers(0, 2**31 - 1)))
            self._params = P.make_params(self.config, strategy)
            self._key = key
            obs, self._state = _reset(key, self._params, self.config)
            return np.array(obs, np.float32), {"t": 0, "pair": 0, "phase": P.SAMPLE}

        def step(self, action):
            if self._state is None:
                raise RuntimeError("call reset() before step()")
            action = np.asarray(action, np.float32).reshape(2)
            obs, self._state, reward, done, info = _step(
                self._key, self._state, action, self._params, self.config
            )
            return np.array(obs, np.float32), float(reward), bool(done), False, _to_python(info)

        def render(self):
            if self.render_mode != "rgb_array" or self._state is None:
                return None
            from hcce.world.render import render_frame

            s = self._state
            p = min(int(s.pair), self.config.n_pairs - 1)
            cue = int(s.cue_sides[p])
            correct = int(P.correct_side(s.cue_sides[p], self._params.schedule[p]))
            rewarded = (0, 1) if correct == P.BOTH else (correct,)
            lamp_on = int(s.k) < self.config.cue_steps and not bool(s.done)
            return render_frame(
                self.config, np.asarray(s.pos), float(s.heading), cue, lamp_on, rewarded
            )

    return TMazeEnv


def register() -> None:
    """Register ``hcce/TMaze-v0`` with Gymnasium (a no-op if it is already registered)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT)


def __getattr__(name: str) -> Any:
    if name == "TMazeEnv":
        return make_tmaze_env_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register_if_available() -> None:
    """Importing this module registers the env, so ``gymnasium.make(
    "hcce.world.gym_env:hcce/TMaze-v0")`` works with no other set-up."""
    try:
        import gymnasium  # noqa: F401
    except ImportError:  # the `gym` extra is not installed: nothing to register with
        return
    register()


_register_if_available()
