"""The repository documents the model itself: the model page, the experiment reference, a
licence and a citation are there, and no code, doc or help text points to a team note that is
not in the repository or carries internal labels (numbered work periods, tracker numbers)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
INTERNAL = re.compile(r"DESIGN|[Ss]ession [0-9]|issue [0-9]")


def test_the_model_is_documented_in_the_repository() -> None:
    for name in ("docs/model.md", "docs/experiments.md", "LICENSE", "CITATION.cff"):
        assert (ROOT / name).is_file(), name
    model = (ROOT / "docs" / "model.md").read_text()
    needles = ("Maniadakis", "SAB 2006", "E_tr", "E_wm", "(eq. 1)", "eqs. (7)–(10)", "## Glossary")
    for needle in needles:
        assert needle in model, needle


def test_no_internal_references() -> None:
    tracked = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "src", "docs", "README.md"],
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    found = []
    for name in tracked:
        path = ROOT / name
        if path.suffix in (".npz", ".png", ".sqlite"):
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if INTERNAL.search(line):
                found.append(f"{name}:{number}: {line.strip()[:80]}")
    assert not found, "\n".join(found[:20])


def test_the_checker_can_fail() -> None:
    assert INTERNAL.search("as DESIGN §3 says") and INTERNAL.search("measured in session 4")
    assert not INTERNAL.search("docs/model.md §3, 2026-12-17 (0efba3d)")
