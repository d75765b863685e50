"""tcmdp.theory.batched: the jax backups and solves agree with the theory's, and its theorems hold at scale."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from theory_strategies import factor_mdps

pytest.importorskip("jax")

from tcmdp import Ball  # noqa: E402
from tcmdp.theory import (  # noqa: E402
    TC,
    PerPsi,
    PsiRect,
    SaRect,
    covering_l1_budget,
    machine_replacement,
    river_swim,
    robust_theorem2_check,
    solve,
    start_value,
)
from tcmdp.theory.batched import (  # noqa: E402
    FORMULATIONS,
    ModelBatch,
    backup_batch,
    machine_replacement_batch,
    random_factor_batch,
    river_swim_batch,
    robust_theorem2_batch,
    solve_batch,
    start_values,
    value_shape,
)

ENSEMBLES = {
    "factor": lambda: random_factor_batch(np.random.default_rng(0), 6, 4, 3, d=2, n_psi=3, gamma=(0.5, 0.95)),
    "river": lambda: river_swim_batch(np.random.default_rng(1), 4, 5, 7),
    "machine": lambda: machine_replacement_batch(np.random.default_rng(2), 4, 6, (3, 4)),
}


def theory_problem(mdp, formulation, ball):
    return {
        "nominal": PerPsi(mdp),
        "static": PerPsi(mdp),
        "psi-rect": PsiRect(mdp),
        "tc": TC(mdp, ball),
        "sa-rect l1": SaRect(mdp, "l1", covering_l1_budget(mdp)),
    }[formulation]


@pytest.mark.parametrize("name", sorted(ENSEMBLES))
def test_batched_solve_gives_the_values_of_the_theory_solve_to_1e_10(name):
    batch, ball, tol = ENSEMBLES[name](), Ball(0.5), 4e-11
    for formulation in FORMULATIONS:
        sol = solve_batch(batch, formulation, tol=tol, ball=ball)
        assert sol.converged.all() and np.all(sol.bound <= tol)
        for b in range(len(batch)):
            mdp = batch.model(b)
            v = solve(theory_problem(mdp, formulation, ball), tol=tol).v
            assert np.abs(v - sol.v[b]).max() <= 1e-10, (formulation, b)
            if formulation in ("tc", "static"):
                assert start_values(batch, sol.v)[b] == pytest.approx(start_value(mdp, v), abs=1e-10)


@settings(max_examples=25, deadline=None)
@given(
    factor_mdps(),
    st.sampled_from([0.0, 0.3, 0.6, 2.0]),
    st.sampled_from(["inf", "2"]),
    st.floats(0.0, 2.0),
    st.integers(0, 99),
)
def test_every_batched_backup_is_the_theory_backup(mdp, L, norm, budget, seed):
    batch, ball = ModelBatch.from_models([mdp]), Ball(L, norm)
    rng = np.random.default_rng(seed)
    for formulation, problem in [
        ("nominal", PerPsi(mdp)),
        ("psi-rect", PsiRect(mdp)),
        ("tc", TC(mdp, ball)),
        ("sa-rect l1", SaRect(mdp, "l1", budget)),
    ]:
        v = rng.random(value_shape(batch, formulation)) / (1 - mdp.gamma)
        tv = backup_batch(batch, formulation, v, ball=ball, budget=budget)
        np.testing.assert_allclose(tv[0], problem.backup(v[0])[0], rtol=0, atol=1e-12, err_msg=formulation)


def test_ensembles_are_seeded_and_their_fixed_parameters_give_the_theory_models():
    a, b = (random_factor_batch(np.random.default_rng(5), 3, 3, 2) for _ in range(2))
    assert np.array_equal(a.kernel, b.kernel) and np.array_equal(a.reward, b.reward)
    river = river_swim_batch(np.random.default_rng(0), 2, 5, 7, 0.95, 0.7, 0.1, 0.0, 1.0)
    assert np.array_equal(river.kernel[1], river_swim(5, 7).kernel)
    assert np.array_equal(river.reward[0], river_swim(5, 7).reward_full)
    machine = machine_replacement_batch(np.random.default_rng(0), 2, 6, (3, 4), 0.95, 0.6, 0.4, 0.6)
    theory = machine_replacement(6, (3, 4))
    assert np.array_equal(machine.kernel[0], theory.kernel) and np.array_equal(machine.reward[1], theory.reward_full)
    assert np.array_equal(machine.nominal_index(), [theory.nominal_index()] * 2)
    # random parameters: models differ, and each is a valid parametric MDP of the theory
    spread = river_swim_batch(np.random.default_rng(3), 5)
    assert len({spread.kernel[b].tobytes() for b in range(5)}) == 5
    assert all(spread.model(b).grid_shape == (11,) for b in range(5))
    assert np.array_equal(spread.nominal_index(), [spread.model(b).nominal_index() for b in range(5)])


@pytest.mark.parametrize("name", sorted(ENSEMBLES))
def test_batched_theorem2_is_the_theory_check(name):
    batch, ball = ENSEMBLES[name](), Ball(0.5)
    pi = np.random.default_rng(0).integers(0, batch.shape[3], size=(len(batch), batch.shape[2]))
    check = robust_theorem2_batch(batch, ball, pi, horizon=4)
    for b in range(len(batch)):
        one = robust_theorem2_check(batch.model(b), ball, pi[b], horizon=4)
        np.testing.assert_allclose(check.J_R[b], one.J_R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(check.drift[b], one.drift, rtol=0, atol=1e-12)
        assert check.L_prime[b] == pytest.approx(one.L_prime, abs=1e-12)
        assert check.tightness[b] == pytest.approx(one.tightness, abs=1e-9)
        assert check.holds[b] == one.holds


@pytest.mark.parametrize("formulation", ["psi-rect", "tc"])
def test_chunks_of_vmapped_models_give_the_values_of_one_model_at_a_time(formulation):
    batch, ball, tol = ENSEMBLES["factor"](), Ball(0.5), 1e-9
    one = solve_batch(batch, formulation, tol=tol, ball=ball)
    for chunk in (4, 6):  # 6 models: padded to 8, and one chunk
        sol = solve_batch(batch, formulation, tol=tol, ball=ball, chunk=chunk)
        assert sol.converged.all() and np.abs(sol.v - one.v).max() <= 2 * tol
        np.testing.assert_array_equal(sol.actions, one.actions)


def test_the_loop_caps_iterations_as_the_theory_solvers_do():
    import jax

    from tcmdp.theory.batched.operators import _cap
    from tcmdp.theory.solvers import iteration_cap
    from tcmdp.theory.solvers.safeguard import SLACK

    cases = [(g, tol, r) for g in (0.0, 0.5, 0.9, 0.999) for tol in (1e-12, 1e-8, 1e-2) for r in (0.0, 1e-9, 1.0, 1e6)]
    with jax.enable_x64(True):
        got = [int(_cap(jax.numpy.float64(g), tol, jax.numpy.float64(r))) for g, tol, r in cases]
    assert got == [iteration_cap(g, tol, r, g + 2 * SLACK * (1 - g)) for g, tol, r in cases]


def test_a_batch_keeps_its_kernels_where_jax_reads_them_in_place():
    import jax

    batch = ENSEMBLES["factor"]()
    taken = batch.take(np.array([4, 1]))
    for b in (batch, taken):
        assert b.kernel.flags.c_contiguous and b.kernel.ctypes.data % 64 == 0
        with jax.enable_x64(True):
            assert jax.device_put(b.kernel).unsafe_buffer_pointer() == b.kernel.ctypes.data
    np.testing.assert_array_equal(taken.kernel, batch.kernel[[4, 1]])


N_SCALE = 10_000  # models of the tests at scale (within 30 s together, jit compilation included)


@pytest.fixture(scope="module")
def scale_batch():
    rng = np.random.default_rng(2024)
    return random_factor_batch(rng, N_SCALE, 4, 3, d=1, n_psi=5, gamma=(0.5, 0.99), density=0.6)


@pytest.mark.parametrize("formulation", ["nominal", "psi-rect", "tc", "sa-rect l1"])
def test_theorem1_every_batched_operator_is_a_gamma_contraction_on_10000_models(scale_batch, formulation):
    batch, rng = scale_batch, np.random.default_rng(7)
    scale = (1 / (1 - batch.gamma)).reshape((-1,) + (1,) * (len(value_shape(batch, formulation)) - 1))
    u, w = (rng.random(value_shape(batch, formulation)) * scale for _ in range(2))
    budget = rng.uniform(0, 2, size=batch.shape[:1] + batch.shape[2:])
    tu, tw = (backup_batch(batch, formulation, x, ball=Ball(0.25), budget=budget) for x in (u, w))
    axes = tuple(range(1, u.ndim))
    gap = np.abs(tu - tw).max(axis=axes) - batch.gamma * np.abs(u - w).max(axis=axes)
    assert gap.max() <= 1e-12, int(gap.argmax())


@pytest.mark.parametrize("L", [0.25, 1.0])
def test_theorem2_holds_on_10000_models_and_the_kernels_share_is_half_attainable(scale_batch, L):
    batch = scale_batch
    pi = np.random.default_rng(3).integers(0, batch.shape[3], size=(len(batch), batch.shape[2]))
    check = robust_theorem2_batch(batch, Ball(L), pi, horizon=4)
    assert check.holds.all(), int(np.flatnonzero(~check.holds)[0])
    assert np.all((check.tightness >= 0) & (check.tightness <= 1 + 1e-9))
    # The kernel's share of L' is attainable only halfway (one step moves J by at most
    # L_r / (1 - gamma) + gamma L_P span(v) / (2 (1 - gamma)), span(v) <= 1 / (1 - gamma)).
    g = batch.gamma
    half = g / (1 - g) ** 2 * check.L_P / 2 + check.L_r / (1 - g)
    assert np.all(check.drift[:, 0] <= half + check.tol)
    assert np.all(np.diff(check.J_R, axis=1) <= 0)  # nature may stay: the worst case only grows with t


def test_batched_inputs_are_validated():
    batch = ENSEMBLES["factor"]()
    with pytest.raises(ValueError, match="formulation must be one of"):
        solve_batch(batch, "kl")
    with pytest.raises(ValueError, match="ball must be a Ball"):
        solve_batch(batch, "tc")
    with pytest.raises(ValueError, match="below what float64 can certify for model"):
        solve_batch(batch, "nominal", tol=1e-18)
    with pytest.raises(ValueError, match=r"v must have shape \(6, 9, 4\)"):
        backup_batch(batch, "nominal", np.zeros((6, 4)))
    with pytest.raises(ValueError, match="ball.units must be 'normalized'"):
        solve_batch(river_swim_batch(np.random.default_rng(0), 3), "tc", ball=Ball(0.1, units="raw"))
    with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
        robust_theorem2_batch(batch, Ball(0.5), np.zeros((6, 4), dtype=int), 0)
    with pytest.raises(ValueError, match="n_models must be an integer >= 1"):
        random_factor_batch(np.random.default_rng(0), 0)
    with pytest.raises(ValueError, match=r"gamma\[0\] must satisfy"):
        ModelBatch(**{**vars(batch), "gamma": np.ones(6)})
    bad = batch.kernel.copy()
    bad[1, 2, 0, 1, 0] += 0.5
    with pytest.raises(ValueError, match=r"kernel\[b=1, g=2, s=0, a=1\] is not a distribution"):
        ModelBatch(**{**vars(batch), "kernel": bad})
    with pytest.raises(ValueError, match=r"models\[1\] must be on a regular grid"):
        ModelBatch.from_models([river_swim(4, 5), river_swim(4, 6)])


def test_the_theory_imports_without_jax_and_batched_names_its_extra():
    code = (
        "import sys; sys.modules['jax'] = None\n"
        "import tcmdp.theory\n"
        "assert 'tcmdp.theory.batched' not in sys.modules\n"
        "import tcmdp.theory.batched\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == (
        "tcmdp.extras.MissingExtraError: tcmdp.theory.batched needs the 'jax' extra (missing: jax); install it with "
        "pip install 'tcmdp[jax]'"
    )


@pytest.mark.parametrize("tol", [np.inf, 1e300])
def test_a_batched_tolerance_that_guarantees_nothing_is_refused(tol):
    batch = ENSEMBLES["river"]()
    with pytest.raises(ValueError, match="at or above the values' whole range of model"):
        solve_batch(batch, "tc", tol=tol, ball=Ball(0.5))


def test_a_nominal_outside_its_box_is_refused():
    batch = ENSEMBLES["river"]()
    nominal = batch.nominal.copy()
    nominal[2, 0] = batch.high[2, 0] + 1.0
    fields = {
        f: getattr(batch, f) for f in ("kernel", "reward", "gamma", "start", "low", "high", "grid_shape", "names")
    }
    with pytest.raises(ValueError, match="nominal\\[2\\] must lie in its box"):
        ModelBatch(**fields, nominal=nominal)
