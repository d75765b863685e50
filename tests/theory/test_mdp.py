import numpy as np
import pytest
import scipy.sparse as sp

from tcmdp import ParamSpace
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models import random_factor_mdp

SPACE = ParamSpace(["x"], [0.0], [1.0])


def _dense(G=2, S=3, A=2, seed=0):
    P = np.random.default_rng(seed).random((G, S, A, S))
    return P / P.sum(axis=3, keepdims=True)


def _make(P, r=None, gamma=0.9, **kw):
    G, S, A, _ = np.shape(P)
    r = np.full((S, A), 0.5) if r is None else r
    return ParametricMDP(SPACE, SPACE.grid(G), P, r, gamma, grid_shape=(G,), **kw)


def test_valid_dense_and_sparse_kernels_give_the_same_backup():
    P = _dense()
    dense = _make(P)
    sparse = _make(P).csr
    m2 = ParametricMDP(SPACE, SPACE.grid(2), sparse, np.full((3, 2), 0.5), 0.9, grid_shape=(2,))
    v = np.random.default_rng(1).random((2, 3))
    np.testing.assert_allclose(dense.q_values(v), m2.q_values(v), atol=1e-14)
    np.testing.assert_allclose(m2.kernel_at(1), P[1], atol=1e-15)
    expected = 0.5 + 0.9 * np.einsum("gsat,gt->gsa", P, v)
    np.testing.assert_allclose(m2.q_values(v), expected, atol=1e-14)
    assert m2.row_index(1, 2, 1) == (1 * 2 + 1) * 3 + 2
    assert m2.reward_rows.shape == (12,)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda P: P.__setitem__((1, 2, 0, 1), P[1, 2, 0, 1] + 0.1), r"kernel row \(g=1, s=2, a=0\) sums to"),
        (lambda P: P.__setitem__((0, 1, 1, 0), np.nan), r"kernel\[g=0, s=1, a=1, s'=0\] is not finite"),
        (
            lambda P: (P.__setitem__((0, 0, 1, 0), -0.2), P.__setitem__((0, 0, 1, 1), P[0, 0, 1, 1] + 0.2)),
            r"kernel\[g=0, s=0, a=1, s'=0\] is negative",
        ),
    ],
)
def test_malformed_dense_kernel_names_the_index(change, message):
    P = _dense()
    change(P)
    with pytest.raises(ValueError, match=message):
        _make(P)


def test_malformed_sparse_kernel_names_the_index():
    P = _dense()
    K = _make(P).csr.tolil()
    row = (1 * 2 + 0) * 3 + 2  # (g=1, s=2, a=0)
    K[row, 3 + 1] += 0.25
    with pytest.raises(ValueError, match=r"kernel row \(g=1, s=2, a=0\) sums to"):
        ParametricMDP(SPACE, SPACE.grid(2), K.tocsr(), np.zeros((3, 2)), 0.9)
    K = _make(P).csr.tolil()
    row = (0 * 2 + 1) * 3 + 1  # (g=0, s=1, a=1) reaching block g=1
    K[row, 3 + 0] = 0.5
    K[row, 0] = 0.0
    K[row, 1] = 0.0
    K[row, 2] = 0.5
    with pytest.raises(ValueError, match=r"row \(g=0, s=1, a=1\) reaches column \(g=1, s'=0\)"):
        ParametricMDP(SPACE, SPACE.grid(2), K.tocsr(), np.zeros((3, 2)), 0.9)
    K = _make(P).csr.copy()
    K.data[5] = -K.data[5]
    with pytest.raises(ValueError, match="is negative"):
        ParametricMDP(SPACE, SPACE.grid(2), K, np.zeros((3, 2)), 0.9)
    with pytest.raises(ValueError, match=r"shape \(G\*S\*A, G\*S\)"):
        ParametricMDP(SPACE, SPACE.grid(2), sp.csr_matrix((7, 6)), np.zeros((3, 2)), 0.9)


@pytest.mark.parametrize("gamma", [1.0, -0.1, 1.5, float("nan")])
def test_bad_gamma(gamma):
    with pytest.raises(ValueError, match="gamma must satisfy 0 <= gamma < 1"):
        _make(_dense(), gamma=gamma)


def test_bad_points_and_gamma_type():
    with pytest.raises(ValueError, match=r"points must lie in Psi .* point 1 is \[5.0"):
        ParametricMDP(SPACE, [[0.0] * SPACE.d, [5.0] * SPACE.d], _dense(), np.zeros((2, 3, 2)), 0.9)
    with pytest.raises(ValueError, match=r"points must have shape \(G, "):
        ParametricMDP(SPACE, [0.0] * SPACE.d, _dense(), np.zeros((2, 3, 2)), 0.9)
    with pytest.raises(ValueError, match="gamma must be a number with 0 <= gamma < 1, got None"):
        _make(_dense(), gamma=None)


def test_bad_shapes_rewards_and_start():
    with pytest.raises(ValueError, match=r"kernel must have shape \(G=3, S, A, S\)"):
        ParametricMDP(SPACE, SPACE.grid(3), _dense(), np.zeros((3, 2)), 0.9)
    with pytest.raises(ValueError, match=r"reward must have shape"):
        _make(_dense(), r=np.zeros((3, 3)))
    r = np.zeros((2, 3, 2))
    r[1, 2, 1] = np.inf
    with pytest.raises(ValueError, match=r"reward\[g=1, s=2, a=1\] is not finite"):
        _make(_dense(), r=r)
    with pytest.raises(ValueError, match="start must sum to 1"):
        _make(_dense(), start=np.array([0.5, 0.2, 0.2]))
    with pytest.raises(ValueError, match=r"start\[1\] must be finite and >= 0"):
        _make(_dense(), start=np.array([1.5, -0.5, 0.0]))
    with pytest.raises(ValueError, match="does not match points"):
        ParametricMDP(SPACE, SPACE.grid(2)[::-1], _dense(), np.zeros((3, 2)), 0.9, grid_shape=(2,))


def test_unit_rewards_are_required_where_a_theorem_needs_them():
    r = np.full((2, 3, 2), 0.5)
    r[1, 0, 1] = 1.5
    m = _make(_dense(), r=r)  # allowed in general
    with pytest.raises(ValueError, match=r"Theorem 2 needs rewards in \[0, 1\]: reward\[g=1, s=0, a=1\] = 1.5"):
        m.require_unit_rewards("Theorem 2")


def test_nominal_index_and_memory():
    m = random_factor_mdp(np.random.default_rng(0), 3, 2, 2, 3)
    assert np.allclose(m.points[m.nominal_index()], [0.5, 0.5])
    assert m.kernel_nbytes() == m.G * 3 * 2 * 3 * 8
