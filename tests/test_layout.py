"""The import directions of docs/model.md §1, checked on the source text (no module is imported)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "src" / "hcce"

# subpackage -> hcce subpackages it must never import (docs/model.md §1)
FORBIDDEN = {
    "coevo": {"neural", "world", "brain", "experiments", "store", "parallel", "viz", "cli"},
    "neural": {"world", "coevo", "brain", "experiments", "store", "parallel", "viz", "cli"},
    "world": {"neural", "coevo", "brain", "experiments", "store", "parallel", "viz", "cli"},
    "brain": {"coevo", "experiments", "store", "parallel", "viz", "cli"},
    "store": {"neural", "world", "cli"},
    # the evaluator reaches the backends as a factory passed by reference
    "parallel": {"experiments", "store", "viz", "cli"},
}
# Optional heavy dependencies are imported lazily, never at module level (docs/model.md §2).
LAZY = {"matplotlib", "ray", "gymnasium", "brian2"}


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(imported module, is_module_level) for every import in a file."""
    tree = ast.parse(path.read_text())
    top_level = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, id(node) in top_level) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against the file's package
                pkg = path.relative_to(SRC.parent).with_suffix("").parts[: -node.level]
                name = ".".join((*pkg, node.module or ""))
            else:
                name = node.module or ""
            found.append((name.rstrip("."), id(node) in top_level))
    return found


def _files(sub: str) -> list[Path]:
    root = SRC / sub
    return sorted(root.rglob("*.py")) if root.is_dir() else []


@pytest.mark.parametrize("sub", sorted(FORBIDDEN))
def test_import_directions(sub: str) -> None:
    for path in _files(sub):
        for name, _ in _imports(path):
            parts = name.split(".")
            if parts[0] == "hcce" and len(parts) > 1:
                assert parts[1] not in FORBIDDEN[sub], f"{path.name} imports {name}"


def test_optional_dependencies_are_lazy() -> None:
    for path in sorted(SRC.rglob("*.py")):
        for name, module_level in _imports(path):
            if module_level:
                assert name.split(".")[0] not in LAZY, f"{path} imports {name} at module level"


def test_checker_sees_a_violation(tmp_path: Path) -> None:
    """The checker itself must be able to fail."""
    bad = SRC / "neural" / "__init__.py"
    names = [n for n, _ in _imports(bad)]
    assert all(not n.startswith("hcce.world") for n in names)
    probe = tmp_path / "probe.py"
    probe.write_text("import hcce.world.robot\nfrom hcce.coevo import engine\n")
    assert [n for n, _ in _imports(probe)] == ["hcce.world.robot", "hcce.coevo"]


# The key tree has one home: the engine's and the evaluation's in coevo/keys.py, the world's
# own documented streams (cue orders, jitter, step noise) in world/protocol.py.
KEY_TREE_FILES = {"coevo/keys.py", "world/protocol.py"}


def _derives_keys(path: Path) -> bool:
    tree = ast.parse(path.read_text())
    return any(isinstance(n, ast.Attribute) and n.attr == "fold_in" for n in ast.walk(tree))


def test_keys_are_derived_in_one_place() -> None:
    found = {p.relative_to(SRC).as_posix() for p in SRC.rglob("*.py") if _derives_keys(p)}
    assert found == KEY_TREE_FILES


def test_key_checker_sees_a_derivation(tmp_path: Path) -> None:
    (tmp_path / "m.py").write_text("import jax\nk = jax.random.fold_in(jax.random.key(0), 1)\n")
    assert _derives_keys(tmp_path / "m.py")


# The epoch loop has one home, the runner's (experiments/loop.py): ask -> evaluate -> tell ->
# persist. The store only persists; nothing else records epochs.
LOOP_FILE = "experiments/loop.py"
ENGINE_STEPS = {"ask", "tell", "epoch"}


def _called(path: Path) -> set[str]:
    """Names of the functions a file calls (``f(...)`` and ``mod.f(...)``)."""
    tree = ast.parse(path.read_text())
    names = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Call):
            f = n.func
            names.add(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return names


def test_the_store_runs_no_epoch() -> None:
    for path in _files("store"):
        assert not _called(path) & ENGINE_STEPS, f"{path.name} steps the engine"


def test_epochs_are_recorded_by_the_loop_alone() -> None:
    found = {
        p.relative_to(SRC).as_posix()
        for p in SRC.rglob("*.py")
        if {"record_epoch", "resume_point"} & _called(p)
    }
    assert found == {LOOP_FILE}


def test_loop_checker_sees_a_call(tmp_path: Path) -> None:
    (tmp_path / "m.py").write_text("from hcce import coevo\ns, log = coevo.tell(e, s, a, m)\n")
    assert "tell" in _called(tmp_path / "m.py")
