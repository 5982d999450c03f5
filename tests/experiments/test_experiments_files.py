"""Experiment files: the shipped ones parse and hold docs/model.md §7's hierarchy; bad files get a
one-line error naming file, line and problem; the secondary score follows docs/model.md §5."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from experiment_cases import STAGE_1, write
from hcce.experiments.build import floored, secondary_for
from hcce.experiments.runner import builtin_experiments, prepare, resolve_experiment
from hcce.experiments.spec import ExperimentError, experiment_from_text
from hcce.experiments.summary import epoch_budget, species_tree


def test_shipped_experiments_parse() -> None:
    names = builtin_experiments()
    for stage in ("motor", "wm-ss", "wm-os", "redesign"):
        assert stage in names and f"demo-{stage}" in names
        resolve_experiment(stage)
        resolve_experiment(f"demo-{stage}")


def test_a_run_directory_named_like_a_builtin_does_not_hide_it(tmp_path, monkeypatch) -> None:
    # `cd runs && hcce run wm-ss`, where runs/wm-ss is an earlier run: the builtin is meant.
    (tmp_path / "wm-ss").mkdir()
    monkeypatch.chdir(tmp_path)
    assert resolve_experiment("wm-ss").name == "wm-ss"


def test_redesign_is_the_papers_fig4() -> None:
    exp = resolve_experiment("redesign")
    decl = {d.name: d for d in exp.species}
    assert decl["CG6"].members == ("CG1", "CG2", "CG3", "CG4", "CG5")
    assert decl["CG2"].members == ("PFC", "PPC->PFC", "PFC->M1", "VTA->PFC", "PFC->PM")
    assert decl["CG4"].members == ("PM", "PM->M1")
    assert decl["CG5"].members == ("VTA", "reward->VTA", "VTA->PM")
    assert decl["CG6"].fitness == {
        "os": "E_tr * sqrt(E_wm * E_c * E_r)",
        "ss": "E_tr * sqrt(E_wm * E_c * E_r)",
    }
    assert (decl["CG1"].frozen, decl["CG1"].from_run) == ("one", "wm-ss")
    assert decl["CG2"].seed_run == "wm-ss"
    sizes = {d.name: d.size for d in exp.species}
    assert sizes["CG6"] == 400 and sizes["CG2"] == sizes["CG4"] == sizes["CG5"] == 300
    assert sizes["PM"] == sizes["VTA->PM"] == 200 and exp.epochs == 70
    assert exp.model.n_synapses == 14194
    tree = species_tree(exp)
    assert [c.name for c in tree.children] == ["CG1", "CG2", "CG3", "CG4", "CG5"]
    assert tree.children[0].size == 1 and tree.children[0].origin == "frozen (one) from wm-ss"


def test_redesign_pm_is_redesign_without_pfc_to_m1() -> None:
    # docs/model.md §7: the same Fig. 4 redesign with PFC->M1 dropped from the model and CG2.
    full, pm = resolve_experiment("redesign"), resolve_experiment("redesign-pm")
    assert "PFC->M1" not in {link.name for link in pm.model.links}
    assert {link.name for link in full.model.links} - {link.name for link in pm.model.links} == {
        "PFC->M1"
    }
    decl = {d.name: d for d in pm.species}
    assert decl["CG2"].members == ("PFC", "PPC->PFC", "VTA->PFC", "PFC->PM")
    assert decl["CG2"].seed_run == "wm-ss"
    same = [d for d in full.species if d.name not in ("CG2", "PFC->M1")]
    assert same == [d for d in pm.species if d.name != "CG2"]
    assert pm.model.n_synapses < full.model.n_synapses
    assert (pm.epochs, pm.evaluation) == (full.epochs, full.evaluation)


def test_redesign_pm_t12_is_redesign_pm_with_twelve_trials() -> None:
    # Ours (docs/reproduction.md): the lifetime's length differs, so that a learner's E_tr
    # can approach 1 while a coin flip at birth stays at 0.5.
    pm, t12 = resolve_experiment("redesign-pm"), resolve_experiment("redesign-pm-t12")
    assert (pm.world.trials, t12.world.trials) == (6, 12)
    assert dataclasses.replace(pm.world, trials=12) == t12.world
    assert (t12.model, t12.species) == (pm.model, pm.species)
    # and the step outside the brain: the shipped stage 2 runs the native one (docs/experiments.md)
    assert (pm.evaluation.env, t12.evaluation.env) == ("xla", "native")
    assert dataclasses.replace(pm.evaluation, env="native") == t12.evaluation
    assert (t12.epochs, t12.seed, t12.measures) == (pm.epochs, pm.seed, pm.measures)
    # A task is a strategy per pair (two pairs a trial): the same strategy, twice the pairs.
    assert {t: s[:12] for t, s in t12.tasks.items()} == pm.tasks
    assert {t: set(s) for t, s in t12.tasks.items()} == {t: set(s) for t, s in pm.tasks.items()}


def test_epoch_budget_by_hand() -> None:
    exp = experiment_from_text(STAGE_1, "s1.toml")
    # top 5 assemblies; coverage of G (4) + A, distance->A, light->A (4 each) + SC, A->SC (4)
    budget = epoch_budget(exp)
    assert budget["top_assemblies"] == 5
    assert budget["max_coverage"] == 4 + 3 * 4 + 2 * 4
    assert budget["max_assembly_steps"] == (5 + 24) * 1 * 2 * 40


def test_auto_secondary_score() -> None:
    assert floored("E_tr * sqrt(E_wm)") == "max(E_tr, 0.001) * sqrt(max(E_wm, 0.001))"
    exp = experiment_from_text(STAGE_1, "s1.toml")
    top = next(d for d in exp.species if d.name == "top")
    assert secondary_for(top) == {"ss": ["max(E_tr, 0.001)", "progress", "lean"]}


def test_each_genome_is_decoded_once_and_repeated_bit_for_bit() -> None:
    import jax
    import numpy as np

    from hcce.neural.params import build_params, repeat_rows

    exp = experiment_from_text(STAGE_1, "s1.toml")
    rng = np.random.default_rng(1)
    batch = {n: rng.random((5, d)) for n, d in exp.model.genome_lengths().items()}
    once = repeat_rows(build_params(exp.model, batch), 3)
    tiled = build_params(exp.model, {n: np.tile(g, (3, 1)) for n, g in batch.items()})
    assert jax.tree.structure(once) == jax.tree.structure(tiled)
    for a, b in zip(jax.tree.leaves(once), jax.tree.leaves(tiled), strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b)) and np.asarray(a).shape[0] == 15


def test_the_lifetime_plan_rows_are_assembly_by_lifetime() -> None:
    """plan_lifetimes: row r·K + i is assembly i in lifetime r (its schedule, its key index),
    the lesioned agent silenced in every row, the K networks decoded once (the rollout repeats
    them); a schedule of the wrong shape is refused."""
    import jax
    import numpy as np

    from hcce.experiments.evaluator import plan_lifetimes
    from hcce.neural.params import build_params

    exp = experiment_from_text(STAGE_1, "s1.toml")
    rng = np.random.default_rng(2)
    batch = {n: rng.random((4, d)) for n, d in exp.model.genome_lengths().items()}
    n_pairs = exp.world.n_pairs
    schedules = np.array([[0] * n_pairs, [1] * n_pairs, [2] * n_pairs])
    keys = jax.random.split(jax.random.key(0), 3)
    agent = exp.model.agents[0].name
    params, out_keys, schedule, mask = plan_lifetimes(exp, batch, keys, schedules, (agent,))
    assert out_keys is keys
    expected = np.array([schedules[r] for r in range(3) for _ in range(4)])
    np.testing.assert_array_equal(np.asarray(schedule), expected)
    assert np.asarray(mask).shape == (12, len(exp.model.agents))
    assert np.asarray(mask)[:, 0].all() and not np.asarray(mask)[:, 1:].any()
    for a, b in zip(
        jax.tree.leaves(params), jax.tree.leaves(build_params(exp.model, batch)), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="schedules"):
        plan_lifetimes(exp, batch, keys, schedules[:2])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("epochs = 2", "epochs = -1"), r"s1\.toml:\d+: epochs must be an integer >= 0"),
        (('ss = "ss"', 'ss = "sometimes"'), r"s1\.toml:\d+: task 'ss': unknown strategy"),
        (("[species.G]", "[species.G]\ncolour = 3"), r"species 'G': unknown key 'colour'"),
        (('"A", "distance->A"', '"A", "sonar->A"'), r"species 'G' lists|unknown|sonar"),
        (("size = 5", "size = 0"), r"size must be an integer >= 1, got 0"),
        (('"A->SC"]', '"A->SC", "X"]'), r"'X'"),
        (("pair_steps = 40", "pair_steps = 3"), r"pair_steps .* must be longer than the cue"),
        (("[world]", "[world]\nlength = 2"), r"s1\.toml:\d+: unknown world setting 'length'"),
        (("[species.G]", "[species.G]\nfrozen = 'one'"), r"frozen species 'G' needs from"),
    ],
)
def test_bad_experiment_files(tmp_path: Path, change, message) -> None:
    text = STAGE_1.replace(*change)
    assert text != STAGE_1
    path = write(tmp_path, "s1", text)
    with pytest.raises(ValueError, match=message) as info:
        prepare(resolve_experiment(path), {})
    assert "\n" not in str(info.value)


def test_unknown_measure_in_fitness_is_refused(tmp_path: Path) -> None:
    text = STAGE_1.replace('ss = "E_tr" }', 'ss = "E_tr * E_wm" }')  # no wm agent declared
    with pytest.raises(ExperimentError, match="E_wm"):
        prepare(resolve_experiment(write(tmp_path, "s1", text)), {})


def test_malformed_toml_names_the_line(tmp_path: Path) -> None:
    path = write(tmp_path, "s1", STAGE_1.replace('name = "s1"', 'name = "s1'))
    with pytest.raises(ExperimentError, match=r"s1\.toml: malformed TOML: .*line 3"):
        resolve_experiment(path)


@pytest.mark.parametrize("brain", ["jax", "native"])
def test_evaluator_rows_do_not_depend_on_their_place(brain: str) -> None:
    """Common random numbers, and rows computed independently of their lane group: permuting
    the batch permutes the measures, bit for bit."""
    import jax
    import numpy as np

    from hcce.experiments.evaluator import Evaluator

    exp = experiment_from_text(STAGE_1.replace('backend = "jax"', 'backend = "auto"'), "s1")
    rng = np.random.default_rng(0)
    lengths = exp.model.genome_lengths()
    batch = {n: rng.random((8, d)) for n, d in lengths.items()}
    if brain == "native":
        from hcce.neural.native import available

        ok, why = available()
        if not ok:
            pytest.skip(f"native kernel unavailable: {why}")
    evaluate = Evaluator(exp, brain)
    key = jax.random.key(3)
    a = evaluate(batch, key)
    perm = rng.permutation(8)
    b = evaluate({n: g[perm] for n, g in batch.items()}, key)
    for m, v in a["ss"].items():
        assert np.array_equal(v[perm], b["ss"][m]), m


def test_new_members_of_a_seeded_cg_are_labelled_new() -> None:
    from experiment_cases import STAGE_2

    text = STAGE_2.replace(
        'size = 4\nfitness = { os = "E_r', 'size = 4\nseed = { run = "s1" }\nfitness = { os = "E_r'
    )
    exp = experiment_from_text(text, "s2.toml")
    present = {"s1": ["top", "G", "A", "distance->A", "light->A", "SC", "A->SC"]}

    def labels(node, out):
        out[node.name] = node.origin
        for child in node.children:
            labels(child, out)
        return out

    declared = labels(species_tree(exp), {})
    known = labels(species_tree(exp, present), {})
    assert declared["H"] == declared["B"] == "seeded from s1"
    assert known["B"] == "new (not in s1)" and known["SC"] == "seeded from s1"
    assert known["A"] == "frozen (one) from s1"


def test_an_accelerator_chunk_is_the_largest_that_fits_its_memory() -> None:
    """On a device with memory to fill, the evaluation chunk grows in multiples of the
    configured one while XLA's memory analysis of the compiled rollout fits the budget; on a
    CPU (no budget) it is the configured one. Oracle: the compiled program at the chosen size
    fits, one chunk more does not (or the epoch's bound stopped it)."""
    from hcce.experiments.evaluator import Evaluator, evaluation_chunk

    exp = experiment_from_text(STAGE_1, "s1")
    evaluate = Evaluator(exp, "jax")
    chunk = exp.evaluation.chunk_size
    assert evaluation_chunk(evaluate, None) == chunk
    one, two = evaluate.memory_bytes(chunk), evaluate.memory_bytes(2 * chunk)
    assert one < two < 3 * one  # memory grows with the batch, about linearly
    budget = one + 2 * (two - one) + (two - one) // 2  # room for three chunks and a half
    picked = evaluation_chunk(evaluate, budget)
    assert picked == 3 * chunk
    assert evaluate.memory_bytes(picked) <= budget < evaluate.memory_bytes(picked + chunk)
    assert evaluation_chunk(evaluate, one // 2) == chunk  # never below the configured
    cap = epoch_budget(exp)["max_evaluations"]
    assert evaluation_chunk(evaluate, 10**15) == -(-cap // chunk) * chunk
