"""Brain backends: the pure-JAX network step or the native C++ kernel, behind one interface.

Both implement docs/model.md §3 and agree with ``hcce.neural.reference`` to a tolerance (not bit for
bit, docs/model.md §8): a run records which one it used. ``auto`` picks the native kernel on CPU
where it could be built, the JAX step on GPUs and wherever it could not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import jax

from hcce.errors import HcceError
from hcce.neural import native
from hcce.neural.network import init_state, motor_from_motor_agent
from hcce.neural.network import step as jax_step
from hcce.neural.params import NetworkParams, repeat_rows

BACKENDS = ("jax", "native")


@dataclass(frozen=True)
class BrainOps:
    """Pure functions of one backend. ``prepare`` runs inside jit, once per rollout;
    ``prepare_repeated(params, reps)`` is ``prepare`` of the rows repeated ``reps`` times
    (row ``r·K + i`` is row ``i``), each row prepared once where the backend can."""

    prepare: Callable[[NetworkParams], Any]
    prepare_repeated: Callable[[NetworkParams, int], Any]
    # (prepared, n) -> the same as n consecutive batches (a leading axis n), each as prepare
    # gives it for its rows alone; None where the backend cannot split it so
    split_prepared: Callable[[Any, int], Any]
    init: Callable[[Any, NetworkParams], Any]
    step: Callable[..., Any]  # (prepared, state, sensors [B, n], lesion [B, A]) -> state
    # (prepared, state, agents) -> {agent: [B, n_E]}, in one go (one transpose on native)
    excitatory_many: Callable[[Any, Any, tuple[str, ...]], dict]


JAX_OPS = BrainOps(
    prepare=lambda params: params,
    prepare_repeated=repeat_rows,
    split_prepared=lambda params, n: jax.tree.map(
        lambda x: x.reshape(n, x.shape[0] // n, *x.shape[1:]), params
    ),
    init=lambda prepared, params: init_state(params),
    step=lambda p, s, x, lesion: jax_step(p, s, x, lesion),
    excitatory_many=lambda p, s, agents: {a: s.activations[a][0] for a in agents},
)

NATIVE_OPS = BrainOps(
    prepare=native.native_params,
    prepare_repeated=native.native_params_repeated,
    split_prepared=native.split_native_params,
    init=native.native_init,
    step=lambda p, s, x, lesion: native.native_step(p, s, x, lesion),
    excitatory_many=native.native_outputs_many,
)


def read_out(ops: BrainOps, prepared: Any, state: Any, lesion, record: tuple[str, ...]):
    """Wheel speeds ``[B, 2]`` and the recorded agents' E activations, reading the brain
    state once: the motor agent's outputs are 0 where it is silenced (docs/model.md §6)."""
    spec = prepared.spec
    acts = ops.excitatory_many(prepared, state, tuple(dict.fromkeys((spec.motor, *record))))
    action = motor_from_motor_agent(spec, acts[spec.motor], lesion)
    return action, {name: acts[name] for name in record}


def resolve_backend(name: str = "auto") -> str:
    """``auto`` -> ``native`` on CPU where the kernel loads, else ``jax``."""
    if name not in (*BACKENDS, "auto"):
        raise HcceError(f"unknown brain backend {name!r}; choose auto, jax or native")
    if name == "auto":
        on_cpu = jax.default_backend() == "cpu"
        return "native" if on_cpu and native.available()[0] else "jax"
    if name == "native":
        native.load()  # raises NativeUnavailable with the reason
    return name


def brain_ops(
    name: str, threads: int | None = None, groups: bool = True, gather: bool | None = None
) -> BrainOps:
    """The backend's functions; ``threads``: the native kernel's threads (None: all cores);
    ``groups``: whether the native kernel may take its group path; ``gather``: its tile path
    by the gather instruction (None: this host's choice). The same numbers either way: the
    last two are there to measure what they gain."""
    ops = {"jax": JAX_OPS, "native": NATIVE_OPS}[name]
    if name == "native" and (threads is not None or gather is not None):
        step = lambda p, s, x, lesion: native.native_step(  # noqa: E731
            p, s, x, lesion, threads=threads, gather=gather
        )
        ops = replace(ops, step=step)
    if name == "native" and not groups:
        ops = replace(
            ops,
            prepare=lambda params: native.native_params(params, groups=False),
            prepare_repeated=lambda params, reps: native.native_params_repeated(
                params, reps, groups=False
            ),
        )
    return ops
