"""A tiny two-stage run (small model, two trials of short pairs) for the report tests."""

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
COMMON = """
[world]
pair_steps = 40
cue_steps = 5
trials = 2
[evaluation]
chunk_size = 8
backend = "jax"
champion_candidates = 2
champion_lifetimes = 2
[ps]
size = 4
"""
STAGE_1 = f"""
format_version = 1
name = "v1"
epochs = 2
{MODEL_1}
{COMMON}
[tasks]
ss = "ss"
[measures]
wm = "A"
[species.G]
members = ["A", "distance->A", "light->A"]
size = 4
[species.top]
members = ["G", "SC", "A->SC"]
size = 5
fitness = {{ ss = "E_tr" }}
"""
STAGE_2 = f"""
format_version = 1
name = "v2"
epochs = 2
{MODEL_2}
{COMMON}
[tasks]
os = "os"
ss = "ss"
[measures]
wm = "A"
choice = "SC"
reward = "B"
[species.G]
members = ["A", "distance->A", "light->A"]
frozen = "one"
from = "v1"
[species.H]
members = ["B", "reward->B", "B->SC"]
size = 4
fitness = {{ os = "E_r * E_tr", ss = "E_r * E_tr" }}
[species.top]
members = ["G", "H", "SC", "A->SC"]
size = 5
fitness = {{ os = "E_tr", ss = "E_tr" }}
[species.SC]
seed = {{ run = "v1" }}
"""
SPECIES_2 = ("top", "G", "A", "distance->A", "light->A", "H", "B", "reward->B", "B->SC", "SC",
             "A->SC")  # fmt: skip


def write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path
