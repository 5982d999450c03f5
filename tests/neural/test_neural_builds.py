"""Every kernel build this machine can execute, against the NumPy reference and each other.

The kernel's numbers are promised not to depend on the build: the x86-64-v3 build (run
wherever the CPU has AVX2, AVX-512 machines included), the x86-64-v4 build where the CPU has
AVX-512, 4, 8 or 16 lanes, the tile and group paths, rows sorted by live count or in row
order all compute the same IEEE operations in the same order. So one lifetime is lived by
every combination and compared bit for bit with the first; the first is compared with the
pure-JAX path and one step of every build with the NumPy reference, to a tolerance. A variant
built with one product deliberately reassociated in the group path only
(``-DHCCE_TEST_REORDER``) must fail the equality: the tests can fail (``pytest -k
broken_path``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from neural_cases import (
    SMALL,
    assert_identical_lifetimes,
    assert_state_matches,
    native_lifetime,
    one,
    random_genomes,
    random_state,
    shared_genomes,
)
from neural_cases import to_reference_state as to_ref

from hcce.errors import HcceError
from hcce.neural import reference
from hcce.neural.native import Build, available, native_params, runnable_isas
from hcce.neural.native import build as native_build
from hcce.neural.native.step import native_step, to_native_state, to_network_state
from hcce.neural.network import init_state, simulate
from hcce.neural.params import build_params

OK, WHY = available()
pytestmark = pytest.mark.skipif(not OK, reason=f"native kernel unavailable: {WHY}")
ISAS = runnable_isas()
LANES = (4, 8, 16)
B = 64  # whole groups at every lane width: both paths run at each
STEPS = 120


@pytest.fixture(scope="module")
def lifetime():
    rng = np.random.default_rng(31)
    params = build_params(SMALL, shared_genomes(SMALL, B, rng))
    seq = jnp.asarray(rng.random((STEPS, B, SMALL.n_sensor_inputs)), jnp.float32)
    lesion = jnp.asarray(rng.random((B, 2)) < 0.2, jnp.float32)
    return params, seq, lesion


@pytest.fixture(scope="module")
def first(lifetime):
    """The plainest combination: the narrowest build, 4 lanes, tile path, rows in order."""
    params, seq, lesion = lifetime
    plain = native_params(params, 4, groups=False, sort_rows=False)
    return native_lifetime(plain, params, seq, lesion, Build(ISAS[0]))


def test_the_first_lifetime_matches_the_jax_path(lifetime, first) -> None:
    params, seq, lesion = lifetime
    final_jax, motors_jax = jax.jit(simulate)(params, init_state(params), seq, lesion)
    np.testing.assert_allclose(first[1], motors_jax, rtol=1e-4, atol=1e-5)
    assert np.abs(first[1]).max() > 1e-3  # the motors did something
    for name in ("P", "M"):
        for s, coef in enumerate(params.agents[name].coef):
            live = np.asarray(coef) != 0
            w_nat = np.asarray(first[0].weights[name][s])[live]
            w_jax = np.asarray(final_jax.weights[name][s])[live]
            np.testing.assert_allclose(w_nat, w_jax, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("isa", ISAS)
@pytest.mark.parametrize("lanes", LANES)
def test_every_build_lives_the_same_lifetime(isa, lanes, lifetime, first) -> None:
    params, seq, lesion = lifetime
    layouts = {
        "group path": native_params(params, lanes),
        "tiles, sorted rows": native_params(params, lanes, groups=False),
        "tiles, row order": native_params(params, lanes, groups=False, sort_rows=False),
    }
    modes = np.asarray(layouts["group path"].modes)
    assert modes.any() and not modes.all()  # both paths run in one step
    for name, nparams in layouts.items():
        if (isa, lanes, name) == (ISAS[0], 4, "tiles, row order"):
            continue  # that is `first`
        try:
            assert_identical_lifetimes(
                params, first, native_lifetime(nparams, params, seq, lesion, Build(isa))
            )
        except AssertionError as exc:
            raise AssertionError(f"{isa}, {lanes} lanes, {name}: {exc}") from None


@pytest.mark.parametrize("isa", ISAS)
def test_one_step_of_every_build_matches_the_reference(isa) -> None:
    rng = np.random.default_rng(32)
    b = 10  # one assembly per rule
    genomes = random_genomes(SMALL, b, rng, rule=np.arange(b))
    params = build_params(SMALL, genomes)
    nparams = native_params(params, 8)
    state = random_state(params, rng)
    sensors = jnp.asarray(rng.random((b, SMALL.n_sensor_inputs)), jnp.float32)
    lesion = jnp.asarray(rng.random((b, 2)) < 0.3, jnp.float32)
    step = jax.jit(native_step, static_argnames="build")
    out = step(nparams, to_native_state(nparams, state), sensors, lesion, build=Build(isa))
    fast = to_network_state(nparams, out)
    for k in range(b):
        net = reference.build(SMALL, one(genomes, k))
        ref = reference.step(net, to_ref(net, state, k), np.asarray(sensors[k]), lesion[k])
        assert_state_matches(net, ref, fast, k, rtol=1e-5, atol=1e-6)


def test_broken_path_is_caught(lifetime, first) -> None:
    # The mutated build reassociates one product of the group path's drive: still the model
    # to float32 rounding, but no longer the tile path's numbers, and the equality must say so.
    params, seq, lesion = lifetime
    broken = Build(ISAS[0], ("HCCE_TEST_REORDER",))
    grouped = native_lifetime(native_params(params, 8), params, seq, lesion, broken)
    tiled = native_lifetime(native_params(params, 8, groups=False), params, seq, lesion, broken)
    assert_identical_lifetimes(params, first, tiled)  # the tile path is untouched
    with pytest.raises(AssertionError):
        assert_identical_lifetimes(params, tiled, grouped)
    np.testing.assert_allclose(grouped[1], first[1], rtol=1e-4, atol=1e-5)


def test_builds_are_named_levels_without_fast_math() -> None:
    for isa in ISAS:
        flags = Build(isa).compile_flags
        assert f"-march={isa}" in flags and "-ffp-contract=off" in flags
        assert not any("native" in f or "fast-math" in f for f in flags)
    assert Build("x86-64-v3").target != Build("x86-64-v3", ("HCCE_TEST_REORDER",)).target


def test_which_levels_a_cpu_runs() -> None:
    v3 = set(native_build.X86_LEVELS["x86-64-v3"])
    v4 = set(native_build.X86_LEVELS["x86-64-v4"])
    runnable = native_build.runnable_isas
    assert runnable(frozenset(v4), "x86_64") == ("x86-64-v3", "x86-64-v4")
    assert runnable(frozenset(v3), "x86_64") == ("x86-64-v3",)
    assert runnable(frozenset(v3 - {"fma"}), "x86_64") == ()  # no FMA: the JAX path
    assert runnable(frozenset(), "aarch64") == ("armv8-a",)


def test_the_kernel_off_leaves_the_jax_path(monkeypatch) -> None:
    from hcce.brain.backend import resolve_backend

    monkeypatch.setenv("HCCE_NATIVE", "0")
    ok, why = available()
    assert not ok and "HCCE_NATIVE=0" in why
    assert resolve_backend("auto") == "jax"
    monkeypatch.setenv("HCCE_NATIVE", "1")
    monkeypatch.setenv("HCCE_ISA", "x86-64-v9")
    ok, why = available()
    assert not ok and "x86-64-v9" in why


def test_a_failed_compile_names_the_compilers_first_error(tmp_path) -> None:
    # gcc ends its output with context (a caret line): the one-line error must carry the
    # line that names the problem, not the last.
    bad = tmp_path / "bad.cc"
    bad.write_text("int f() {\n  return no_such_name;\n}\n")
    out = tmp_path / "lib.so"
    with pytest.raises(native_build.NativeUnavailable) as caught:
        native_build._compile([bad], out, native_build.compiler(), native_build.default_build())
    message = str(caught.value)
    assert message.startswith("compiling the native kernel failed: ")
    assert "bad.cc:2" in message and "error:" in message and "no_such_name" in message
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]  # nothing half-built left


@pytest.mark.skipif("x86-64-v4" not in ISAS, reason="the gather instruction is in AVX-512 builds")
@pytest.mark.parametrize("lanes", (8, 16))
def test_the_gather_instruction_and_scalar_loads_live_the_same_lifetime(
    lanes, lifetime, first, monkeypatch
) -> None:
    # Which way the tile path reads presynaptic values is chosen per host for speed; both
    # must load the same values. The choice is read when a call is traced: each setting gets
    # its own traced function, and its program must carry the attribute it asked for.
    from hcce.neural.native import native_init, native_simulate, to_network_state

    params, seq, lesion = lifetime
    nparams = native_params(params, lanes, groups=False)  # the tile path: where it gathers
    build = Build("x86-64-v4")
    for how, attribute in (("instruction", "gather = 1"), ("loads", "gather = 0")):
        monkeypatch.setenv("HCCE_GATHER", how)
        sim = jax.jit(lambda *a, build: native_simulate(*a, build=build), static_argnames="build")
        args = (nparams, native_init(nparams, params), seq, lesion)
        assert attribute in sim.lower(*args, build=build).as_text()
        final, motors = sim(*args, build=build)
        lived = (to_network_state(nparams, final), np.asarray(motors))
        try:
            assert_identical_lifetimes(params, first, lived)
        except AssertionError as exc:
            raise AssertionError(f"{lanes} lanes, HCCE_GATHER={how}: {exc}") from None


def test_the_gather_choice(monkeypatch) -> None:
    monkeypatch.delenv("HCCE_GATHER", raising=False)
    monkeypatch.setattr(native_build, "cpu_vendor", lambda: "AuthenticAMD")
    assert not native_build.hardware_gather()  # slower on every AMD core measured
    monkeypatch.setattr(native_build, "cpu_vendor", lambda: "GenuineIntel")
    assert native_build.hardware_gather()
    monkeypatch.setenv("HCCE_GATHER", "loads")
    assert not native_build.hardware_gather()
    monkeypatch.setenv("HCCE_GATHER", "fast")
    with pytest.raises(HcceError, match=r"HCCE_GATHER='fast': choose instruction or loads"):
        native_build.hardware_gather()
