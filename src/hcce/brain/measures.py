"""The measures of a closed-loop lifetime (model.md §5), reduced on the fly: eq. (3)–(6), progress.

One accumulator per assembly, updated once per step inside the rollout's ``lax.scan`` (``vmap``
it over assemblies), so memory is fixed whatever the number of steps: per measured agent two
state sums ``[2, N]`` and counts, E_c's per-pair buffer, and ``[2·T]`` per-pair outcomes.

- eq. (3) ``E_tr = R_left · R_right · (1 − sqrt(B / (2·T·M)))^3``;
- eq. (4)–(6) ``E = (v_u/m_u + v_v/m_v) · min(Σ_{p^u>p^v}(p^u − p^v), Σ_{p^v>p^u}(p^v − p^u))
  / (N/2)``, with the states and steps of E_wm (PFC: cue left/right, delay + response),
  E_c (PM: the pair's choice left/right, response) and E_r (VTA: the arm rewarded, reward steps);
- progress (ours, tie-breaking): the mean over pairs of each pair's furthest path progress;
- lean (ours, tie-breaking): how far the robot's path leans to the pair's correct side before
  it chooses, ``0.5 + 0.5 · mean(s · x / arm_reach)`` over the sample, delay and response
  steps (s = −1 when the correct arm is the left one, +1 the right one; under `any`, the cue
  side), so 0.5 for a path that ignores the cue. It is graded where E_tr is 0: a robot that
  always turns the same way scores E_tr = 0 whatever it does, but one whose path bends even a
  little towards the cued side scores above 0.5.

API: ``acc = init_accumulator(config, n_neurons)``; per step ``acc = update(acc, info,
activations)`` with the world step's ``info`` (only :data:`RECORD_KEYS` are read; extra keys are
ignored) and ``{agent: excitatory activations [N]}``; at the end ``finalize(acc, config)``.

Timing. ``info`` of step t describes state t (its phase, cue, correct side, reward) with the
pair's choice and progress as they stand at the step's end (:mod:`hcce.world.env`). The
activations passed with it are those the network computed *in* step t from observation t,
a(t+1), the ones that drive step t's action: so a reward step's activations have seen the
reward sensors, and the all-zero a(0) is never measured. The accumulator itself just pairs what
it is given; :mod:`hcce.brain.measures_reference` must be fed the same pairing.

The strategy is never a compile-time constant: the correct side per step comes with ``info``,
so one compiled accumulator serves SS, OS, `any` and reversals.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp

from hcce.neural.ordered import ordered_sum
from hcce.world.config import WorldConfig
from hcce.world.protocol import BOTH, DELAY, LEFT, NO_CHOICE, PARKED, RESPONSE, REWARD, RIGHT

# The keys of a world step's ``info`` that :func:`update` reads.
RECORD_KEYS = (
    "pair",
    "phase",
    "cue_side",
    "correct_side",
    "choice",
    "chose",
    "rewarded",
    "reward",
    "bump",
    "progress",
    "pair_end",
    "pos",
)


@dataclasses.dataclass(frozen=True)
class Measure:
    """One scalar measure of a lifetime, as fitness expressions, logs and reports name it."""

    name: str
    meaning: str  # one line, printed beside its value
    agent: str | None = None  # the MeasureConfig field naming the agent it reads (off with it)
    pattern: bool = False  # one of eq. (3)-(6): a panel of the fitness figure


# The one list of scalar measures (``finalize`` returns them and per-pair/per-trial arrays).
CATALOG = (
    Measure("E_tr", "reward on both sides times the bump penalty, eq. 3", pattern=True),
    Measure(
        "E_wm",
        "working memory: the wm agent's contrast between cue left and right, eq. 4",
        agent="wm_agent",
        pattern=True,
    ),
    Measure(
        "E_c",
        "choice: the choice agent's contrast between the two answers, eq. 5",
        agent="c_agent",
        pattern=True,
    ),
    Measure(
        "E_r",
        "reward: the reward agent's contrast between the two arms' rewards, eq. 6",
        agent="r_agent",
        pattern=True,
    ),
    Measure("progress", "how far along the path to an end zone, 1 = an arm reached"),
    Measure("lean", "how far the path leans to the correct side before choosing, 0.5 = not at all"),
    Measure("correct_pairs", "fraction of pairs ending in the correct arm"),
    Measure("R_left", "reward share in pairs whose correct arm is the left"),
    Measure("R_right", "reward share in pairs whose correct arm is the right"),
    Measure("bumps", "wall contacts per lifetime"),
)
BY_NAME = {m.name: m for m in CATALOG}
MEASURES = tuple(m.name for m in CATALOG if m.pattern)  # eq. (3)-(6)


def scalar_names(config: MeasureConfig) -> tuple[str, ...]:
    """The scalar measures a lifetime under ``config`` has (those of switched-off agents not)."""
    return tuple(m.name for m in CATALOG if m.agent is None or getattr(config, m.agent))


@dataclasses.dataclass(frozen=True)
class MeasureConfig:
    """Static measure settings: which agent each pattern measure reads, and the protocol sizes.

    An agent name of ``None`` switches that measure off: it is neither accumulated nor returned
    (so a fitness expression naming it fails loudly instead of reading a silent 0).
    ``reward_steps`` sets the maximum of R_left/R_right (T · reward_steps, eq. 3); ``eps`` guards
    the mean activation m in the v/m terms of eq. (4)–(6).
    """

    trials: int = 6  # T
    pair_steps: int = 200  # M
    reward_steps: int = 10
    arm_reach: float = 0.35  # lean: lateral positions are divided by it
    wm_agent: str | None = "PFC"
    c_agent: str | None = "PM"
    r_agent: str | None = "VTA"
    eps: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("trials", "pair_steps", "reward_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"MeasureConfig.{name} must be an int >= 1, got {value!r}")
        if not self.eps > 0:
            raise ValueError(f"MeasureConfig.eps must be > 0, got {self.eps}")
        if not self.arm_reach > 0:
            raise ValueError(f"MeasureConfig.arm_reach must be > 0, got {self.arm_reach}")
        for name in ("wm_agent", "c_agent", "r_agent"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or not value):
                raise ValueError(f"MeasureConfig.{name} must be an agent name or None")

    @classmethod
    def for_world(cls, world: WorldConfig, **kwargs: Any) -> MeasureConfig:
        """The measure config matching a world's T, M and reward steps."""
        sizes = dict(
            trials=world.trials,
            pair_steps=world.pair_steps,
            reward_steps=world.reward_steps,
            arm_reach=world.maze.arm_reach,
        )
        return cls(**{**sizes, **kwargs})

    @property
    def n_pairs(self) -> int:
        return 2 * self.trials

    @property
    def lifetime_steps(self) -> int:
        """2·T·M (eq. 3)."""
        return 2 * self.trials * self.pair_steps

    @property
    def agents(self) -> tuple[str, ...]:
        """The agents whose activations :func:`update` needs, without repeats."""
        names = (self.wm_agent, self.c_agent, self.r_agent)
        return tuple(dict.fromkeys(n for n in names if n is not None))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PatternAcc:
    """Activation sums per state (u = LEFT, v = RIGHT) and how many steps each state had."""

    sums: jax.Array  # float32 [2, N]
    counts: jax.Array  # int32 [2]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ChoiceAcc:
    """E_c: the state (the choice) is known only at the choice, so the pair's response steps
    wait in a buffer until then; the buffer is dropped at the pair's end."""

    pattern: PatternAcc
    buffer: jax.Array  # float32 [N]
    buffer_count: jax.Array  # int32 ()


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Acc:
    """Everything the measures need, fixed-size. Per-pair fields are as they stand at the pair's
    last step seen; pairs not reached keep their initial values (no choice, cue/correct −1)."""

    bumps: jax.Array  # int32 (): B of eq. (3)
    pair_reward: jax.Array  # float32 [2T]: reward received in the pair
    pair_progress: jax.Array  # float32 [2T]: furthest path progress in the pair
    pair_choice: jax.Array  # int32 [2T]: NO_CHOICE / LEFT / RIGHT
    pair_rewarded: jax.Array  # bool [2T]: the pair ended in a correct arm
    pair_cue_side: jax.Array  # int32 [2T]
    pair_correct_side: jax.Array  # int32 [2T]: LEFT / RIGHT / BOTH
    lean_sum: jax.Array  # float32 (): sum of s · x / arm_reach over the steps before a choice
    lean_steps: jax.Array  # int32 (): how many steps that sum has
    wm: PatternAcc | None
    c: ChoiceAcc | None
    r: PatternAcc | None
    config: MeasureConfig = dataclasses.field(metadata=dict(static=True))


def _pattern(n: int) -> PatternAcc:
    return PatternAcc(jnp.zeros((2, n), jnp.float32), jnp.zeros((2,), jnp.int32))


def _size(n_neurons: Mapping[str, int], name: str | None) -> int:
    if name not in n_neurons:
        raise KeyError(f"no neuron count for agent {name!r}; given: {sorted(n_neurons)}")
    n = n_neurons[name]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"agent {name!r} needs a neuron count >= 1, got {n!r}")
    return n


def init_accumulator(
    config: MeasureConfig, n_neurons: Mapping[str, int], batch: int | None = None
) -> Acc:
    """An empty accumulator; ``n_neurons[agent]`` = excitatory neurons of each measured agent.

    ``batch`` adds a leading axis of that many identical accumulators, ready for ``vmap``.
    """
    p, i32 = config.n_pairs, jnp.int32
    acc = Acc(
        bumps=jnp.zeros((), i32),
        pair_reward=jnp.zeros((p,), jnp.float32),
        pair_progress=jnp.zeros((p,), jnp.float32),
        pair_choice=jnp.full((p,), NO_CHOICE, i32),
        pair_rewarded=jnp.zeros((p,), bool),
        pair_cue_side=jnp.full((p,), -1, i32),
        pair_correct_side=jnp.full((p,), -1, i32),
        lean_sum=jnp.zeros((), jnp.float32),
        lean_steps=jnp.zeros((), i32),
        wm=None if config.wm_agent is None else _pattern(_size(n_neurons, config.wm_agent)),
        c=None
        if config.c_agent is None
        else ChoiceAcc(
            _pattern(n := _size(n_neurons, config.c_agent)),
            jnp.zeros((n,), jnp.float32),
            jnp.zeros((), i32),
        ),
        r=None if config.r_agent is None else _pattern(_size(n_neurons, config.r_agent)),
        config=config,
    )
    if batch is not None:
        acc = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), acc)
    return acc


def _read(activations: Mapping[str, jax.Array], name: str, n: int) -> jax.Array:
    if name not in activations:
        raise KeyError(f"measures need the activations of {name!r}; given: {sorted(activations)}")
    a = jnp.asarray(activations[name])
    if a.shape != (n,):
        raise ValueError(f"activations of {name!r} must have shape ({n},), got {a.shape}")
    return a.astype(jnp.float32)


def _counted_side(correct_side: jax.Array, cue_side: jax.Array) -> jax.Array:
    """The side a pair counts for in eq. (3) and in lean: its correct arm, or under `any`
    (correct side BOTH) its cue side."""
    return jnp.where(correct_side == BOTH, cue_side, correct_side)


def _add(acc: PatternAcc, side: jax.Array, on: jax.Array, a: jax.Array, count=1) -> PatternAcc:
    """Add ``a`` (and ``count`` steps) to state ``side`` where ``on``; a select, not a scatter,
    because a vmapped scatter is slow on XLA:CPU."""
    w = (jnp.arange(2) == side) & on
    return PatternAcc(
        acc.sums + jnp.where(w[:, None], a[None, :], 0.0),
        acc.counts + jnp.where(w, count, 0).astype(jnp.int32),
    )


def update(acc: Acc, record: Mapping[str, jax.Array], activations: Mapping[str, jax.Array]) -> Acc:
    """Fold one step in: ``record`` is the world step's ``info``, ``activations`` maps each
    measured agent to its excitatory activations [N] paired with that step (module doc)."""
    cfg = acc.config
    pair = jnp.asarray(record["pair"], jnp.int32)
    phase = jnp.asarray(record["phase"], jnp.int32)
    choice = jnp.asarray(record["choice"], jnp.int32)
    valid = pair < cfg.n_pairs  # steps past the lifetime (pair = 2T) count for nothing
    hot = jnp.arange(cfg.n_pairs) == pair
    reward = jnp.asarray(record["reward"], jnp.float32)
    progress = jnp.asarray(record["progress"], jnp.float32)
    sided = (choice == LEFT) | (choice == RIGHT)  # an end zone, not NO_CHOICE
    cue_side = jnp.asarray(record["cue_side"], jnp.int32)
    correct = jnp.asarray(record["correct_side"], jnp.int32)
    side = _counted_side(correct, cue_side)
    sign = jnp.where(side == RIGHT, 1.0, jnp.where(side == LEFT, -1.0, 0.0))
    before = valid & (phase != REWARD) & (phase != PARKED) & (sign != 0.0)
    x = jnp.asarray(record["pos"], jnp.float32)[0]
    new = dict(
        lean_sum=acc.lean_sum + jnp.where(before, sign * x / cfg.arm_reach, 0.0),
        lean_steps=acc.lean_steps + before.astype(jnp.int32),
        bumps=acc.bumps + (jnp.asarray(record["bump"]).astype(bool) & valid).astype(jnp.int32),
        pair_reward=acc.pair_reward + jnp.where(hot, reward, 0.0),
        pair_progress=jnp.where(hot, jnp.maximum(acc.pair_progress, progress), acc.pair_progress),
        pair_choice=jnp.where(hot, choice, acc.pair_choice),
        pair_rewarded=jnp.where(hot, jnp.asarray(record["rewarded"], bool), acc.pair_rewarded),
        pair_cue_side=jnp.where(hot, cue_side, acc.pair_cue_side),
        pair_correct_side=jnp.where(hot, correct, acc.pair_correct_side),
    )
    if acc.wm is not None:  # eq. (4): cue side, delay and response steps
        a = _read(activations, cfg.wm_agent, acc.wm.sums.shape[-1])
        on = valid & ((phase == DELAY) | (phase == RESPONSE))
        new["wm"] = _add(acc.wm, cue_side, on, a)
    if acc.c is not None:  # eq. (5): response steps, assigned to the side chosen at the choice
        a = _read(activations, cfg.c_agent, acc.c.buffer.shape[-1])
        resp = valid & (phase == RESPONSE)
        buffer = acc.c.buffer + jnp.where(resp, a, 0.0)
        count = acc.c.buffer_count + resp.astype(jnp.int32)
        chose = valid & jnp.asarray(record["chose"], bool) & sided
        pattern = _add(acc.c.pattern, choice, chose, buffer, count)
        drop = chose | jnp.asarray(record["pair_end"], bool)  # a pair without choice is left out
        new["c"] = ChoiceAcc(
            pattern, jnp.where(drop, 0.0, buffer), jnp.where(drop, 0, count).astype(jnp.int32)
        )
    if acc.r is not None:  # eq. (6): the arm the reward is received in, reward steps
        a = _read(activations, cfg.r_agent, acc.r.sums.shape[-1])
        new["r"] = _add(acc.r, choice, valid & (phase == REWARD) & sided, a)
    return dataclasses.replace(acc, **new)


def pattern_measure(sums: jax.Array, counts: jax.Array, eps: float = 1e-6) -> jax.Array:
    """The shared form of eq. (4)–(6), divided by its maximum N/2, from state sums [..., 2, N]
    and counts [..., 2]; 0 where a state never occurred."""
    n = sums.shape[-1]
    occurred = jnp.all(counts > 0, axis=-1)
    p = sums / jnp.maximum(counts, 1)[..., None].astype(sums.dtype)  # p^u, p^v
    # Ordered sums, not jnp.mean/sum: the same bits in every batch shape (hcce.neural.ordered).
    m = ordered_sum(p) / n
    v = ordered_sum((p - m[..., None]) ** 2) / n  # population variance over neurons
    contrast = ordered_sum(v / jnp.maximum(m, eps))
    d = p[..., 0, :] - p[..., 1, :]
    split = jnp.minimum(ordered_sum(jnp.maximum(d, 0.0)), ordered_sum(jnp.maximum(-d, 0.0)))
    return jnp.where(occurred, contrast * split / (n / 2), 0.0)


def finalize(acc: Acc, config: MeasureConfig | None = None) -> dict[str, jax.Array]:
    """The measures of the lifetime (works on one accumulator or a batch with leading axes).

    Keys: ``E_tr``, ``R_left``, ``R_right``, ``bumps``, ``progress``, ``lean``, ``correct_pairs``
    (fraction of the 2·T pairs ending in a correct arm), ``trial_correct`` [T] (both pairs of
    the trial correct), the per-pair outcome ``pair_choice``, ``pair_rewarded``,
    ``pair_reward``, ``pair_progress``, ``pair_cue_side``, ``pair_correct_side`` [2T], and
    ``E_wm``, ``E_c``, ``E_r`` for the measures the config switches on.
    """
    if config is not None and config != acc.config:
        raise ValueError("finalize: config differs from the one the accumulator was made with")
    cfg = acc.config
    side = _counted_side(acc.pair_correct_side, acc.pair_cue_side)  # eq. (3)
    best = float(cfg.trials * cfg.reward_steps)
    r_left = ordered_sum(jnp.where(side == LEFT, acc.pair_reward, 0.0)) / best
    r_right = ordered_sum(jnp.where(side == RIGHT, acc.pair_reward, 0.0)) / best
    bump_rate = jnp.clip(acc.bumps.astype(jnp.float32) / cfg.lifetime_steps, 0.0, 1.0)
    rewarded = acc.pair_rewarded
    out = {
        "E_tr": r_left * r_right * (1.0 - jnp.sqrt(bump_rate)) ** 3,
        "R_left": r_left,
        "R_right": r_right,
        "bumps": acc.bumps,
        "progress": ordered_sum(acc.pair_progress) / cfg.n_pairs,
        "lean": 0.5
        + 0.5 * jnp.clip(acc.lean_sum / jnp.maximum(acc.lean_steps, 1).astype(jnp.float32), -1, 1),
        "correct_pairs": ordered_sum(rewarded.astype(jnp.float32)) / cfg.n_pairs,
        "trial_correct": jnp.all(rewarded.reshape(*rewarded.shape[:-1], cfg.trials, 2), -1),
        "pair_choice": acc.pair_choice,
        "pair_rewarded": rewarded,
        "pair_reward": acc.pair_reward,
        "pair_progress": acc.pair_progress,
        "pair_cue_side": acc.pair_cue_side,
        "pair_correct_side": acc.pair_correct_side,
    }
    if acc.wm is not None:
        out["E_wm"] = pattern_measure(acc.wm.sums, acc.wm.counts, cfg.eps)
    if acc.c is not None:
        out["E_c"] = pattern_measure(acc.c.pattern.sums, acc.c.pattern.counts, cfg.eps)
    if acc.r is not None:
        out["E_r"] = pattern_measure(acc.r.sums, acc.r.counts, cfg.eps)
    return out
