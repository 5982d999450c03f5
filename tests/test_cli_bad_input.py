"""Bad input, tried as a user would: every case is exit code 2 and one line on stderr naming
the problem, no traceback, and nothing computed or written first (in-process, Typer's
runner). The cases include every one a first-hour tryout found short."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hcce.cli import app
from hcce.experiments.loop import evolve

runner = CliRunner()

NO_SPECIES = """extends = "wm-ss"
name = "orphan"
[model.agents.V2]
e_grid = [3, 3]
i_grid = [2, 2]
"""
BAD_MEMBER = """extends = "wm-ss"
name = "member"
[species.CG1]
members = ["PPC", "distance->PPC", "light->V2"]
"""
FILES = {
    "orphan.toml": NO_SPECIES,
    "member.toml": BAD_MEMBER,
    "broken.toml": "name = [unclosed\n",
    "loop-a.toml": 'extends = "loop-b.toml"\nname = "a"\n',
    "loop-b.toml": 'extends = "loop-a.toml"\nname = "b"\n',
    "nobase.toml": 'extends = "no-such-base"\nname = "x"\n',
    "badstudy.toml": 'format_version = 1\nname = "s"\nseeds = []\n',
}

# (arguments, a piece of the one line expected); {d} is a scratch directory with FILES and runs
CASES = [
    # experiments: hcce validate runs the checks hcce run runs
    ("validate nosuch", "no shipped experiment 'nosuch'"),
    ("validate wm-ss --set ps.size=-5", "[ps] size must be an integer >= 1, got -5"),
    ("validate wm-ss --set species.top.size=0", "species 'top': size must be an integer >= 1"),
    ("validate wm-ss --set species.CG1.size=2.5", "size must be an integer >= 1, got 2.5"),
    ('validate wm-ss --set species.CG2.fitness.ss="E_trr"', "names unknown measure 'E_trr'"),
    ('validate wm-ss --set species.CG2.fitness.ss="E_tr*"', "does not parse"),
    ("validate {d}/orphan.toml", "agent 'V2' is in no species"),
    ("validate {d}/member.toml", "member 'light->V2' is no species, agent or link"),
    ("validate {d}/broken.toml", "broken.toml"),
    ("validate {d}/loop-a.toml", "loop-a.toml"),
    ("validate {d}/nobase.toml", "no-such-base"),
    ("validate {d}/missing.toml", "missing.toml"),
    ("validate wm-ss --set world.trials=0", "[world] trials must be >= 1, got 0"),
    ('validate wm-ss --set world.trials="six"', "[world] trials must be an int"),
    ("validate wm-ss --set world.pair_steps=-1", "[world] pair_steps must be >= 1"),
    ("validate wm-ss --set world.stem_length=0.9", "unknown world setting 'stem_length'"),
    ("validate wm-ss --set world.maze.stem_lenght=0.9", "allowed: arm_reach, arm_width"),
    ("validate wm-ss --set world.maze.stem_length=-1", "[world.maze] stem_length must be > 0"),
    ("validate wm-ss --set world.robot.v_max=0", "[world.robot] v_max must be > 0"),
    ("validate wm-ss --set world.maze=3", "[world.maze] must be a table"),
    ("validate wm-ss --set nosuchkey=1", "unknown experiment key 'nosuchkey' (allowed:"),
    ("validate wm-ss --set ==", "expected KEY=VALUE"),
    ("validate wm-ss --set epochs=-2", "epochs must be an integer >= 0"),
    ("validate wm-ss --set seed=-1", "seed must be an integer >= 0"),
    ("validate wm-ss --set format_version=2", "format_version must be 1"),
    ('validate wm-ss --set evaluation.coverage="weird"', "coverage must be one of best"),
    ("validate wm-ss --set evaluation.lifetimes=0", "lifetimes must be an integer >= 1"),
    ('validate wm-ss --set evaluation.backend="gpu"', "backend must be one of auto, jax"),
    ('validate wm-ss --set evaluation.env="numpy"', "env must be one of xla, native"),
    ("validate wm-ss --set evaluation.chunk_size=0", "chunk_size must be an integer >= 1"),
    ("validate wm-ss --set evaluation.champion_candidates=0", "champion_candidates must be"),
    ("validate wm-ss --set evaluation.nosuch=1", "unknown evaluation setting 'nosuch'"),
    ("validate wm-ss --set species.CG1.operators.mutation_prob=2", "mutation_prob must be in"),
    ("validate wm-ss --set ps.operators.tournament_size=0", "tournament_size must be >= 1"),
    ("validate wm-ss --set ps.operators.replace_fraction=1.5", "replace_fraction must be in"),
    ('validate wm-ss --set measures.wm="V9"', "measure 'wm' names unknown agent 'V9'"),
    ("validate wm-ss --set measures.nosuch=1", "unknown measure agent 'nosuch'"),
    ('validate wm-ss --set tasks.ss="xx"', "unknown strategy 'xx'"),
    ("validate wm-ss --set species.CG9.size=3", "species 'CG9' has no members"),
    ('validate wm-ss --set species.CG1.frozen="one"', 'needs from = "RUN"'),
    ("validate wm-ss --set species.CG1.seed=3", 'seed must be { run = "NAME" }'),
    ('validate wm-ss --set model.motor="V9"', "motor agent 'V9' is not an agent"),
    ("validate wm-ss --set model.agents.PPC.e_grid=[0,5]", "E grid must be two integers"),
    # runs: refused before any work, nothing left behind
    ("run nosuch", "no shipped experiment 'nosuch'"),
    ("run motor --backend weird --out {d}/r1", "unknown evaluation backend 'weird'"),
    ("run wm-ss --source motor --out {d}/r2", "expected NAME=RUN_DIR or NAME=CHAMPION"),
    ("run wm-ss --source motor=/nonexistent --out {d}/r3", "no run directory or champion"),
    ("run motor --out {d}/finished", "holds a finished run; refusing to overwrite it"),
    ("run motor --out {d}/unfinished", "holds an unfinished run; resume it"),
    ("run motor --out {d}/afile", "output path exists and is not a directory"),
    ("run motor --out {d}/foreign", "directory is not empty and holds no hcce run"),
    ("run motor --workers 2 --out {d}/r4", "address, workers and gpus_per_worker need the ray"),
    # resume
    ("resume nosuch", "no such run directory"),
    ("resume {d}/neverstarted", "the run never started"),
    ("resume {d}/finished", "the run is finished; nothing to resume"),
    ("resume {d}/unfinished --set world.trials=3", "--set changes the experiment"),
    ("resume {d}/unfinished --epochs 1", "2 epochs are complete already"),
    # the command line itself
    ("resume {d}/unfinished --epochs 0", "Invalid value for '--epochs'"),
    ("run", "hcce run: Missing argument 'experiment'"),
    ("nosuchcommand", "No such command 'nosuchcommand'"),
    ("study run wm-ss-from-motor --nosuch 1", "No such option: --nosuch"),
    ("replay motor --lifetimes many", "Invalid value for '--lifetimes'"),
    ("resume {d}/badjson", "field 'resumes' must be a list"),
    ("resume {d}/edited", "was changed since the run started"),
    ("resume {d}/unfinished --out {d}/foreign", "exists and is not empty"),
    # champions: replay, criteria, inspect
    ("replay nosuch", "no champion file, run directory or shipped champion"),
    ("replay motor --task xx", "unknown strategy 'xx'"),
    ("replay motor --figure {d}/nodir/f.png", "no such directory"),
    ("replay motor --trace {d}/nodir/t.npz", "no such directory"),
    ("replay motor --lesion V9", "lesion 'V9': no such agent"),
    ("replay motor --set world.trials=0", "[world] trials must be >= 1"),
    ("criteria nosuch", "no champion file, run directory or shipped champion"),
    ("criteria motor", "is not a stage-1 champion"),
    ("criteria wm-ss --stage 3", "--stage '3': choose 1, 2 or auto"),
    ("criteria wm-ss --markdown {d}/nodir/x.md", "no such directory"),
    ("criteria redesign --control motor", "is not a stage-1 champion"),
    ("criteria redesign --control nosuch", "no champion file"),
    ("criteria wm-ss --set nosuch=1", "unknown experiment key 'nosuch'"),
    ("inspect nosuch", "no champion file, run directory or shipped champion"),
    # reports, studies, benchmarks
    ("report nosuch", "no such run directory"),
    ("report {d}/neverstarted", "the run never started"),
    ("report {d}/finished --out {d}/afile/r.html", "no such directory"),
    ("bench nonsense", "unknown benchmark 'nonsense'"),
    ("study run nosuch", "no study file or shipped study"),
    ("study run wm-ss-from-motor --seed 99", "no seed or stage 99"),
    ("study run {d}/badstudy.toml", "badstudy.toml"),
    ("study report nosuch", "not a study directory"),
]


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent / "store"))
    import store_kill_child as toy

    d = tmp_path_factory.mktemp("bad")
    for name, text in FILES.items():
        (d / name).write_text(text)
    toy.run_toy(d / "finished", 2)
    for name in ("unfinished", "badjson", "edited"):
        engine, evaluate = toy.engine_and_evaluator()
        from hcce import store

        with store.RunDir.create(d / name, toy.CONFIG, "kill-toy", seed=toy.SEED) as run:
            evolve(engine, evaluate, 2, run=run)
    info = json.loads((d / "badjson" / "run.json").read_text())
    (d / "badjson" / "run.json").write_text(json.dumps({**info, "resumes": "oops"}))
    (d / "edited" / "config.toml").write_text(toy.CONFIG + "trials = 3\n")
    (d / "neverstarted").mkdir()
    (d / "neverstarted" / "config.toml").write_text(toy.CONFIG)
    (d / "afile").write_text("x")
    (d / "foreign").mkdir()
    (d / "foreign" / "thesis.tex").write_text("x")
    return d


@pytest.mark.parametrize(("args", "expected"), CASES, ids=[a for a, _ in CASES])
def test_bad_input_is_one_line_and_exit_2(scratch, args, expected) -> None:
    before = sorted(p.name for p in scratch.iterdir())
    result = runner.invoke(app, shlex.split(args.format(d=scratch)))
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert "Traceback" not in result.output, result.output
    assert len(lines) == 1, lines
    assert expected in lines[0], lines[0]
    assert sorted(p.name for p in scratch.iterdir()) == before  # nothing left behind


def test_the_table_is_as_long_as_promised() -> None:
    assert len(CASES) >= 58
