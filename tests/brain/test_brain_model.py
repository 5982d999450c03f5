"""Model files: the paper's stage-2 model parses to the right network; bad files get a
one-line error naming the file, the line and the problem."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from hcce.bench.models import stage2_spec
from hcce.brain.model import ModelFileError, load_model, model_from_dict, model_to_dict

STAGE2 = """\
format_version = 1
motor = "SC"
links = [
  "distance->PPC", "light->PPC", "PPC->M1", "M1->SC", "distance->SC", "PPC->PFC",
  "PFC->M1", "PFC->PM", "PM->M1", "reward->VTA", "VTA->PFC", "VTA->PM",
]

[agents.PPC]
e_grid = [5, 5]
i_grid = [3, 3]
[agents.PFC]
e_grid = [6, 6]
i_grid = [3, 3]
[agents.PM]
e_grid = [5, 5]
i_grid = [3, 3]
[agents.VTA]
e_grid = [4, 4]
i_grid = [2, 2]
[agents.M1]
e_grid = [5, 5]
i_grid = [3, 3]
[agents.SC]
e_grid = [4, 4]
i_grid = [2, 2]
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "model.toml"
    path.write_text(text)
    return path


def test_stage2_model_file(tmp_path: Path) -> None:
    spec = load_model(_write(tmp_path, STAGE2))
    assert spec == stage2_spec()
    assert spec.n_synapses == 14194  # docs/model.md §9: "about 14k synapses"
    assert spec.genome_lengths()["PFC->M1"] == 72 and spec.genome_lengths()["reward->VTA"] == 16


def test_round_trip_through_dict() -> None:
    spec = stage2_spec()
    assert model_from_dict(model_to_dict(spec)) == spec


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (STAGE2.replace('motor = "SC"', 'motor = "SC'), r"model\.toml: malformed TOML: .*line 2"),
        (STAGE2.replace('"PM->M1"', '"PM->M2"'), r"model\.toml:5: link 'PM->M2': target 'M2'"),
        (STAGE2.replace('"PM->M1"', '"PM-M1"'), r"model\.toml:5: link 'PM-M1' is not"),
        (
            STAGE2.replace(
                "e_grid = [4, 4]\ni_grid = [2, 2]\n", "e_grid = [0, 4]\ni_grid = [2, 2]\n", 1
            ),
            r"model\.toml:\d+: agent 'VTA': E grid",
        ),
        (STAGE2.replace("e_grid = [6, 6]", "e_grid = [6]"), r"model\.toml:\d+: agent 'PFC' e_grid"),
        (STAGE2 + "\n[neural]\nradius = 2\n", r"unknown neural setting 'radius'"),
        (STAGE2.replace('motor = "SC"', 'motor = "BG"'), r"motor agent 'BG'"),
        (STAGE2.replace("format_version = 1", "format_version = 9"), r"format_version 9"),
        ("colour = 1\n" + STAGE2, r"model\.toml:1: unknown model key 'colour'"),
    ],
)
def test_bad_model_files(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ModelFileError, match=message) as info:
        load_model(_write(tmp_path, text))
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="cannot read the model file"):
        load_model(tmp_path / "nope.toml")
    assert tomllib.loads(STAGE2)["motor"] == "SC"
