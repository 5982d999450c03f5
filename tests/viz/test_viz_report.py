"""``hcce report`` of a tiny real two-stage run, opened in headless Chromium: the page loads
with no console message, every figure decodes and is not blank (in the browser and on a
screenshot), the species tree names every species; and reports of damaged runs."""

from __future__ import annotations

import json
import re
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner
from viz_browser import chromium, open_page, screenshot
from viz_cases import SPECIES_2, STAGE_1, STAGE_2, write

from hcce import store
from hcce.cli import app
from hcce.experiments.runner import run_experiment
from hcce.viz.report import write_report

# species tree, fitness, measures, 3 agent planes, 3 heat maps per task (A wm, SC choice,
# B reward), 2 trial figures
N_FIGURES = 1 + 1 + 1 + 3 + 2 * 3 + 2
WHITE_GIF = "R0lGODlhAQABAIAAAP///wAAACH5BAEAAAAALAAAAAABAAEAAAICRAEAOw=="  # one white pixel


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    files = tmp_path_factory.mktemp("files")
    run_experiment(write(files, "v1", STAGE_1), root / "v1")
    run_experiment(write(files, "v2", STAGE_2), root / "v2")
    return root


@pytest.fixture(scope="module")
def report(runs: Path) -> Path:
    out = runs / "v2-report.html"
    result = CliRunner().invoke(app, ["report", str(runs / "v2"), "--out", str(out),
                                      "--lifetimes", "3", "--brain", "jax"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert f"report: {out}" in result.output.replace("\n", "")
    return out


@pytest.fixture(scope="module")
def browser() -> str:
    found = chromium()
    if found is None:
        pytest.skip("no headless browser: /usr/bin/chromium is missing and could not be "
                    "installed (scripts/ensure-chromium.sh needs root and apt-get)")  # fmt: skip
    return found


def test_report_is_self_contained(report: Path) -> None:
    text = report.read_text(encoding="utf-8")
    assert "<script" not in text
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", text)
    assert not re.search(r"url\(", text)
    assert len(re.findall(r'<img class="figure"[^>]* src="data:image/png;base64,', text)) == (
        N_FIGURES
    )
    for section in ("facts", "species", "fitness", "structure", "activity", "trials"):
        assert f'<section id="{section}">' in text
    assert 'class="note"' not in text  # nothing is missing from a finished run


def test_report_in_headless_chromium(report: Path, browser: str, tmp_path: Path) -> None:
    page = open_page(browser, report, tmp_path)
    assert page.console == []  # no console error (nor any other console message)
    assert len(page.images) == N_FIGURES
    for im in page.images:
        assert im["ok"], f"figure {im['alt']!r} did not decode"
        assert im["width"] > 100 and im["height"] > 100, im
        assert im["variance"] > 50, f"figure {im['alt']!r} is blank ({im['variance']:.1f})"
    # the species tree names every species of the run, each once
    named = re.findall(r'<li data-species="([^"]+)"', page.dom)
    assert sorted(named) == sorted(s.replace(">", "&gt;") for s in SPECIES_2)
    for label in ("frozen (one) from v1", "seeded from v1", "new"):
        assert label in page.dom
    # a screenshot of the page: every figure's region has contrast on screen too
    height = min(int(page.height) + 20, 16000)
    pixels = screenshot(browser, report, tmp_path, 1280, height).astype(np.float64)
    grey = pixels @ np.array([0.299, 0.587, 0.114])
    assert grey.var() > 50
    for im in page.images:
        top, left = int(im["top"]), int(im["left"])
        bottom, right = top + int(im["shown_height"]), left + int(im["shown_width"])
        if bottom > grey.shape[0]:
            continue  # below the screenshot's limit
        region = grey[top:bottom, left:right]
        assert region.size and region.var() > 50, f"figure {im['alt']!r} is blank on screen"


def test_the_probe_can_fail(browser: str, tmp_path: Path) -> None:
    """The browser checks see a console error and a broken figure."""
    bad = tmp_path / "bad.html"
    bad.write_text(
        '<!DOCTYPE html><html><body><img alt="broken" src="data:image/png;base64,AAAA">'
        f'<img alt="white" src="data:image/gif;base64,{WHITE_GIF}">'
        '<script>console.error("boom")</script></body></html>'
    )
    page = open_page(browser, bad, tmp_path)
    assert any("boom" in line for line in page.console)
    broken, white = page.images
    assert not broken["ok"]
    assert white["ok"] and white["variance"] == 0


def _copy(runs: Path, name: str, tmp_path: Path) -> Path:
    dest = tmp_path / name
    shutil.copytree(runs / name, dest, ignore=shutil.ignore_patterns(".lock"))
    return dest


def test_run_without_epochs_or_champion(tmp_path: Path) -> None:
    path = tmp_path / "v1"
    with store.RunDir.create(path, STAGE_1, "v1", seed=0):
        pass  # killed before the first epoch finished
    notes: list[str] = []
    out = write_report(path, on_note=notes.append)
    text = out.read_text(encoding="utf-8")
    assert out == path / "report.html"
    assert any("no epoch has finished yet" in n for n in notes)
    assert any("champion" in n and "no champion yet" in n for n in notes)
    for name in ("top", "G", "A", "distance->A".replace(">", "&gt;"), "SC"):
        assert f'data-species="{name}"' in text  # the species tree is still shown
    assert '<section id="trials">' in text and "no champion to show" in text


def test_missing_champion_still_shows_evolution(runs: Path, tmp_path: Path) -> None:
    path = _copy(runs, "v1", tmp_path)
    (path / "champion.npz").unlink()
    (path / "champion.json").unlink()
    notes: list[str] = []
    text = write_report(path, tmp_path / "r.html", on_note=notes.append).read_text()
    assert any(n.startswith("champion:") and "no champion yet" in n for n in notes)
    assert text.count('<img class="figure"') == 3  # species tree, fitness and measures


def test_older_formats_are_named(runs: Path, tmp_path: Path) -> None:
    path = _copy(runs, "v1", tmp_path)
    info = json.loads((path / "run.json").read_text())
    (path / "run.json").write_text(json.dumps({**info, "format_version": 0}))
    record = json.loads((path / "champion.json").read_text())
    (path / "champion.json").write_text(json.dumps({**record, "format_version": 0}))
    notes: list[str] = []
    text = write_report(path, tmp_path / "r.html", on_note=notes.append).read_text()
    assert any("run format version 0, this hcce reads versions 1, 2" in n for n in notes)
    assert any(n.startswith("champion:") for n in notes)
    assert 'data-species="top"' in text and text.count('<img class="figure"') == 3
    with sqlite3.connect(path / "metrics.sqlite") as db:
        db.execute("UPDATE info SET value = '0' WHERE key = 'schema_version'")
    db.close()
    notes.clear()
    text = write_report(path, tmp_path / "r.html", on_note=notes.append).read_text()
    assert any("metrics schema version '0', expected 1" in n for n in notes)
    assert "the metrics database could not be read" in text and 'data-species="top"' in text


def test_cli_inspect_of_a_redesign_shows_where_species_came_from(runs: Path) -> None:
    result = CliRunner().invoke(app, ["inspect", str(runs / "v2")])
    assert result.exit_code == 0, result.output
    rows = {
        ln.split()[0]: ln for ln in result.output.split("species")[-1].splitlines() if ln.strip()
    }
    assert "frozen (one) from v1" in rows["G"] and "frozen (one) from v1" in rows["A"]
    assert "seeded from v1" in rows["SC"] and "new" in rows["H"] and "new" in rows["B"]


def test_cli_refuses_what_is_no_run(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert result.exit_code == 2
    assert "not an hcce run directory (no run.json)" in result.output
    assert "Traceback" not in result.output


def test_demo_shows_the_rise_the_shipped_champion_and_the_report(
    runs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`hcce demo` (its three runs stood in for by a tiny run): the stage-0 run's fitness
    rise as its metrics hold it, the shipped stage-2 champion's per-trial success on fresh
    lifetimes with its figures, what demo size cannot reach, and the stage-0 run's report."""
    import hcce.experiments.demo as demo_module

    motor = _copy(runs, "v2", tmp_path)

    def stand_in(out: Path, on_epoch=None, say=print) -> dict[str, Path]:
        out.mkdir(parents=True, exist_ok=True)
        return {"demo-motor": motor / "champion.npz"}

    monkeypatch.setattr(demo_module, "demo", stand_in)
    monkeypatch.setattr(demo_module, "LIFETIMES", 2)
    import hcce.experiments.replay as replay_module

    replayed: list[str] = []
    real_replay = replay_module.replay

    def counted(champion, *args, **kwargs):
        replayed.append(champion.source)
        return real_replay(champion, *args, **kwargs)

    monkeypatch.setattr(replay_module, "replay", counted)
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    with store.RunDir.open(motor) as run:
        best = run.metrics().epochs()["best_score"]
    assert f"best fitness {best[0]:.2f} -> {max(best):.2f} in {len(best)} epochs" in text
    assert "far too small to learn" in text
    for task in ("OS", "SS"):
        assert f"{task} rewards: trial 1..6 correct in" in text
        assert "every trial from the third on correct in" in text
    for task in ("os", "ss"):
        assert (tmp_path / "out" / f"redesign-pm-t12-{task}.png").stat().st_size > 10_000
    assert f"report:{motor / 'report.html'}" in "".join(result.output.split())
    page = (motor / "report.html").read_text()
    assert 'data-species="H"' in page
    # the demo's replays of the shipped champion go into the report as they are: the shipped
    # champion is replayed once per strategy (by the demo), the run's champion by the report
    shown = page[page.index('<section id="shown">') :]
    assert "redesign-pm-t12" in shown and shown.count("Fig. 5-6 layout") == 2
    assert replayed.count("shipped:redesign-pm-t12") == 2 and len(replayed) == 4


def test_cli_report_writes_the_evolution_figures(runs: Path, tmp_path: Path, monkeypatch) -> None:
    from hcce.viz import fitness

    drawn = []
    real = fitness.fitness_figure
    monkeypatch.setattr(fitness, "fitness_figure", lambda *a, **k: drawn.append(1) or real(*a, **k))
    out = tmp_path / "figs"
    args = ["report", str(runs / "v1"), "--out", str(tmp_path / "r.html"), "--lifetimes", "1"]
    result = CliRunner().invoke(app, [*args, "--brain", "jax", "--figures", str(out)])
    assert result.exit_code == 0, result.output
    assert len(drawn) == 1  # the page's figure is the one saved, not drawn again
    import matplotlib.image as mpimg

    for name in ("fitness.png", "measures.png"):
        pixels = mpimg.imread(out / name)
        assert pixels.shape[0] > 100 and pixels.shape[1] > 100
        assert pixels[..., :3].std() > 0.05  # curves and axes, not a blank canvas
    assert sorted(p.name for p in out.iterdir()) == ["fitness.png", "measures.png"]


def test_cli_report_figures_of_a_run_without_epochs_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "v1"
    with store.RunDir.create(path, STAGE_1, "v1", seed=0):
        pass
    result = CliRunner().invoke(app, ["report", str(path), "--figures", str(tmp_path / "f")])
    assert result.exit_code == 2
    assert "no epoch has finished yet" in result.output and "Traceback" not in result.output
