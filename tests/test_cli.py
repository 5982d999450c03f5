"""The ``hcce`` command: bad arguments get a one-line error and a non-zero exit, no traceback."""

from __future__ import annotations

from typer.testing import CliRunner

from hcce import __version__
from hcce.cli import app

runner = CliRunner()


def test_version() -> None:
    result = runner.invoke(app, ["version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_unknown_benchmark_is_a_clear_error() -> None:
    result = runner.invoke(app, ["bench", "nonsense"])
    assert result.exit_code == 2
    assert "unknown benchmark 'nonsense'" in result.output
    assert "Traceback" not in result.output


def test_bad_option_value() -> None:
    result = runner.invoke(app, ["bench", "network", "--host-devices", "0"])
    assert result.exit_code == 2
    assert "Traceback" not in result.output


def test_error_text_in_brackets_prints_as_written(tmp_path) -> None:
    path = tmp_path / "bare.toml"
    path.write_text('format_version = 1\nname = "bare"\n[model]\nmotor = "SC"\n')
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "needs an [agents.NAME] table" in result.output  # not swallowed as markup
    assert "Traceback" not in result.output
