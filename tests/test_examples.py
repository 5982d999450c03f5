"""The scripts in examples/ run as a reader would run them, at small sizes, and print what
they promise (their main() is called in-process)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested() -> None:
    assert sorted(p.stem for p in EXAMPLES.glob("*.py")) == [
        "evolve_in_python", "gym_policy", "replay_champion"
    ]  # fmt: skip


def test_replay_champion_draws_fig6(tmp_path, capsys) -> None:
    out = tmp_path / "fig6.png"
    result = _example("replay_champion").main(
        ["--champion", "wm-ss", "--task", "ss", "--lifetimes", "2", "--trials", "2",
         "--out", str(out)]
    )  # fmt: skip
    assert out.stat().st_size > 10_000
    np.testing.assert_array_equal(result["per_trial"], [1.0, 1.0])  # the SS champion, SS rewards
    assert "trial 2: correct in 100% of 2 lifetimes" in capsys.readouterr().out


def test_a_champion_drives_the_gym_env() -> None:
    pytest.importorskip("gymnasium")
    result = _example("gym_policy").main(["--champion", "wm-ss", "--trials", "1"])
    assert result["pairs"] == 2 and result["correct"] == 2  # what its replay does
    assert result["reward"] > 0


def test_evolve_in_python_calls_back_every_epoch(tmp_path, capsys) -> None:
    result = _example("evolve_in_python").main(
        ["--epochs", "2", "--size", "8", "--out", str(tmp_path / "run")]
    )
    out = capsys.readouterr().out
    assert out.count("assemblies evaluated") == 2 and len(result["best"]) == 2
    assert Path(result["champion"]).is_file()
