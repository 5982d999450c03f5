"""Tiny two-stage experiments (small model, short lifetimes), shared by the tests of
experiments, parallel backends and the report (importable from every test directory)."""

from __future__ import annotations

from pathlib import Path

MODEL_1 = """
[model]
motor = "SC"
links = ["distance->A", "light->A", "A->SC"]
[model.agents.A]
e_grid = [3, 3]
i_grid = [1, 1]
[model.agents.SC]
e_grid = [2, 2]
i_grid = [1, 1]
"""
MODEL_2 = """
[model]
motor = "SC"
links = ["distance->A", "light->A", "A->SC", "reward->B", "B->SC"]
[model.agents.A]
e_grid = [3, 3]
i_grid = [1, 1]
[model.agents.B]
e_grid = [2, 2]
i_grid = [1, 1]
[model.agents.SC]
e_grid = [2, 2]
i_grid = [1, 1]
"""


def stage_texts(
    prefix: str = "s", trials: int = 1, pattern_measures: bool = False
) -> tuple[str, str]:
    """Stage 1 (``{prefix}1``) and a redesign on top of it (``{prefix}2``): G frozen from
    stage 1's champion, SC seeded from its population, H new. ``pattern_measures`` also
    switches on E_wm (agent A) and E_c (agent SC)."""
    common = f"""
[world]
pair_steps = 40
cue_steps = 5
trials = {trials}
[evaluation]
chunk_size = 8
backend = "jax"
champion_candidates = 2
champion_lifetimes = 2
[ps]
size = 4
"""
    wm = '[measures]\nwm = "A"' if pattern_measures else ""
    wm_c = 'wm = "A"\nchoice = "SC"' if pattern_measures else ""
    stage_1 = f"""
format_version = 1
name = "{prefix}1"
epochs = 2
{MODEL_1}
{common}
[tasks]
ss = "ss"
{wm}
[species.G]
members = ["A", "distance->A", "light->A"]
size = 4
[species.top]
members = ["G", "SC", "A->SC"]
size = 5
fitness = {{ ss = "E_tr" }}
"""
    stage_2 = f"""
format_version = 1
name = "{prefix}2"
epochs = 2
{MODEL_2}
{common}
[tasks]
os = "os"
ss = "ss"
[measures]
{wm_c}
reward = "B"
[species.G]
members = ["A", "distance->A", "light->A"]
frozen = "one"
from = "{prefix}1"
[species.H]
members = ["B", "reward->B", "B->SC"]
size = 4
fitness = {{ os = "E_r * E_tr", ss = "E_r * E_tr" }}
[species.top]
members = ["G", "H", "SC", "A->SC"]
size = 5
fitness = {{ os = "E_tr", ss = "E_tr" }}
[species.SC]
seed = {{ run = "{prefix}1" }}
"""
    return stage_1, stage_2


STAGE_1, STAGE_2 = stage_texts()


def write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


def tiny_study(name: str, seeds, stage: str, experiment: Path, epochs: int) -> str:
    """A study's text at test size (checks every 2 epochs on 2 lifetimes, test on 2) with one
    stage-1 stage ``stage`` of ``experiment``; more ``[[stage]]`` tables may be appended."""
    return f"""format_version = 1
name = "{name}"
seeds = {list(seeds)}
[check]
every = 2
lifetimes = 2
[test]
lifetimes = 2
[[stage]]
name = "{stage}"
experiment = "{experiment}"
criterion = 1
epochs = {epochs}
"""
