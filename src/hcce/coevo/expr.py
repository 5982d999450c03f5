"""Fitness expressions (docs/model.md §6): ``f^k_{s,t}`` computed from one assembly's measures.

Two forms, both referred to by a plain string so an experiment file (and a checkpoint) can
hold them as data:

* an **expression** in a tiny language parsed with :mod:`ast` and never ``eval``-ed: measure
  names, numeric constants, ``+ - * / **``, unary ``-``/``+``, parentheses and the whitelisted
  functions of :data:`FUNCTIONS` (``sqrt``, ``abs``, ``floor``, ``exp``, ``log``, elementwise
  ``min``/``max`` of two or more arguments, ``clip(x, lo, hi)``). Example:
  ``"E_tr * sqrt(max(E_wm, 1e-3))"``;
* ``"@name"``: a Python callable registered with :func:`register_fitness` (or passed to the
  engine in ``functions``), called as ``fn(measures) -> array``.

Every expression is vectorised: ``measures`` maps a measure name to a float array ``[K]``
(one value per distinct assembly) and the result is a float64 array ``[K]``.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import reduce

import numpy as np

from .errors import FitnessExpressionError

Measures = Mapping[str, np.ndarray]
FitnessFn = Callable[[Measures], np.ndarray]


def _nary(ufunc: np.ufunc) -> Callable[..., np.ndarray]:
    def apply(*args: np.ndarray) -> np.ndarray:
        return reduce(ufunc, args)

    return apply


# name -> (function, minimum arity, maximum arity or None)
FUNCTIONS: dict[str, tuple[Callable[..., np.ndarray], int, int | None]] = {
    "sqrt": (np.sqrt, 1, 1),
    "abs": (np.abs, 1, 1),
    "floor": (np.floor, 1, 1),
    "exp": (np.exp, 1, 1),
    "log": (np.log, 1, 1),
    "min": (_nary(np.minimum), 2, None),
    "max": (_nary(np.maximum), 2, None),
    "clip": (np.clip, 3, 3),
}

_BINOPS: dict[type, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    ast.Add: np.add,
    ast.Sub: np.subtract,
    ast.Mult: np.multiply,
    ast.Div: np.divide,
    ast.Pow: np.power,
}

# The process-wide registry of named fitness callables ("@name").
_REGISTRY: dict[str, FitnessFn] = {}


def register_fitness(name: str, fn: FitnessFn) -> FitnessFn:
    """Register ``fn`` so that expressions can refer to it as ``"@name"``."""
    if not name.isidentifier():
        raise FitnessExpressionError(f"fitness function name {name!r} is not an identifier")
    if not callable(fn):
        raise FitnessExpressionError(f"fitness function {name!r} is not callable")
    _REGISTRY[name] = fn
    return fn


def registered_fitness() -> dict[str, FitnessFn]:
    """A copy of the registry of named fitness callables."""
    return dict(_REGISTRY)


@dataclass(frozen=True)
class Expression:
    """A compiled fitness expression. ``names`` is the set of measures it reads (``None``
    for a registered callable, whose needs are unknown until it runs)."""

    text: str
    names: frozenset[str] | None
    _fn: Callable[[Measures], np.ndarray] = field(repr=False, compare=False)

    def __call__(self, measures: Measures, size: int) -> np.ndarray:
        if self.names is not None:
            missing = sorted(self.names - set(measures))
            if missing:
                raise FitnessExpressionError(
                    f"fitness expression {self.text!r} names unknown measure {missing[0]!r}"
                    f" (measures: {', '.join(sorted(measures)) or 'none'})"
                )
        # Non-finite results are reported by the caller, who knows species and task.
        with np.errstate(all="ignore"):
            out = np.asarray(self._fn(measures), dtype=np.float64)
        if out.shape not in ((), (size,)):
            raise FitnessExpressionError(
                f"fitness expression {self.text!r} gave shape {out.shape}, expected ({size},)"
            )
        return np.broadcast_to(out, (size,)).copy()


def compile_expression(
    text: str,
    functions: Mapping[str, FitnessFn] | None = None,
    measures: frozenset[str] | None = None,
) -> Expression:
    """Parse ``text`` into an :class:`Expression`.

    ``functions`` extends the registry for ``"@name"`` references; ``measures``, if given,
    is the set of measure names the expression may read (checked now, not at run time).
    """
    if not isinstance(text, str):
        raise FitnessExpressionError(f"fitness expression {text!r} is not a string")
    stripped = text.strip()
    if stripped.startswith("@"):
        name = stripped[1:]
        table = {**_REGISTRY, **(functions or {})}
        if name not in table:
            raise FitnessExpressionError(
                f"fitness expression {text!r} names unregistered function {name!r}"
            )
        fn = table[name]

        def call(m: Measures) -> np.ndarray:
            try:
                return fn(m)
            except KeyError as err:  # the callable read a measure the evaluator lacks
                raise FitnessExpressionError(
                    f"fitness function {text!r} reads unknown measure {err.args[0]!r}"
                ) from None

        return Expression(text, None, call)
    try:
        tree = ast.parse(stripped, mode="eval")
    except SyntaxError as err:
        raise FitnessExpressionError(
            f"fitness expression {text!r}: syntax error at column {err.offset}"
        ) from None
    names: set[str] = set()
    fn = _compile(tree.body, text, names)
    if measures is not None:
        unknown = sorted(names - measures)
        if unknown:
            raise FitnessExpressionError(
                f"fitness expression {text!r} names unknown measure {unknown[0]!r}"
                f" (declared: {', '.join(sorted(measures)) or 'none'})"
            )
    return Expression(text, frozenset(names), fn)


def _compile(node: ast.AST, text: str, names: set[str]) -> Callable[[Measures], np.ndarray]:
    """Turn one node of the whitelisted grammar into a closure over the measures."""
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise FitnessExpressionError(f"fitness expression {text!r}: constant {value!r}")
        if not math.isfinite(value):
            raise FitnessExpressionError(f"fitness expression {text!r}: constant {value!r}")
        const = np.float64(value)
        return lambda m: const
    if isinstance(node, ast.Name):
        name = node.id
        if name in FUNCTIONS:
            raise FitnessExpressionError(
                f"fitness expression {text!r}: function {name!r} used as a measure"
            )
        names.add(name)
        return lambda m: np.asarray(m[name], dtype=np.float64)
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        op = _BINOPS[type(node.op)]
        left, right = _compile(node.left, text, names), _compile(node.right, text, names)
        return lambda m: op(left(m), right(m))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        operand = _compile(node.operand, text, names)
        if isinstance(node.op, ast.USub):
            return lambda m: np.negative(operand(m))
        return operand
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            raise FitnessExpressionError(
                f"fitness expression {text!r}: unknown function {what!r}"
                f" (allowed: {', '.join(sorted(FUNCTIONS))})"
            )
        fname = node.func.id
        func, lo, hi = FUNCTIONS[fname]
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
            raise FitnessExpressionError(
                f"fitness expression {text!r}: {fname}() takes positional arguments only"
            )
        n = len(node.args)
        if n < lo or (hi is not None and n > hi):
            want = f"{lo}" if lo == hi else f"{lo} or more" if hi is None else f"{lo}-{hi}"
            raise FitnessExpressionError(
                f"fitness expression {text!r}: {fname}() takes {want} arguments, got {n}"
            )
        args = [_compile(a, text, names) for a in node.args]
        return lambda m: func(*(a(m) for a in args))
    raise FitnessExpressionError(
        f"fitness expression {text!r}: {type(node).__name__} {ast.unparse(node)!r} is not allowed"
    )
