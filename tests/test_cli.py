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


def test_host_devices_are_read_before_jax_starts() -> None:
    """XLA takes its host device count once, at JAX's first import: the entry point reads
    ``--host-devices`` from the command line before any command runs."""
    import subprocess
    import sys

    from hcce.cli import host_devices_asked

    assert host_devices_asked(["bench", "network", "--host-devices", "1"]) == 1
    assert host_devices_asked(["bench", "--host-devices=3", "--quick"]) == 3
    assert host_devices_asked(["run", "motor"]) == 2
    assert host_devices_asked(["bench", "--host-devices", "0"]) == 2  # the option refuses it
    code = ("import os, sys; sys.argv = ['hcce', 'bench', '--host-devices', '1']; "
            "import hcce.cli as c; c.app = lambda: None; os.environ.pop('XLA_FLAGS', None); "
            "c.main(); print(os.environ['XLA_FLAGS'])")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "--xla_force_host_platform_device_count=1" in out.stdout, out.stderr


def test_error_text_in_brackets_prints_as_written(tmp_path) -> None:
    path = tmp_path / "bare.toml"
    path.write_text('format_version = 1\nname = "bare"\n[model]\nmotor = "SC"\n')
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "needs an [agents.NAME] table" in result.output  # not swallowed as markup
    assert "Traceback" not in result.output


def test_help_joins_each_commands_summary_into_one_paragraph() -> None:
    """Docstrings wrap at the source's line length; the help text rewraps them to the terminal
    (a summary broken where the source broke it reads as two half-lines)."""
    result = runner.invoke(app, ["--help"], terminal_width=200, env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "one line each, with where each comes from." in result.output
    study = runner.invoke(app, ["study", "--help"], terminal_width=200, env={"COLUMNS": "200"})
    assert "each stopped at its first met check and then tested" in study.output
