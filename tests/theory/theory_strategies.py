"""Strategies and small models shared by the theory tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from tcmdp.theory.models import random_factor_mdp


@st.composite
def factor_mdps(draw, max_states: int = 4, max_actions: int = 3, dims=(1, 2), max_psi: int = 4):
    """A random factor model (dense kernel) with 2-``max_states`` states and a 1-D or 2-D psi grid."""
    seed = draw(st.integers(0, 2**31 - 1))
    S = draw(st.integers(2, max_states))
    A = draw(st.integers(2, max_actions))
    d = draw(st.sampled_from(dims))
    n = draw(st.integers(2, max_psi if d == 1 else 3))
    gamma = draw(st.sampled_from([0.5, 0.8, 0.9]))
    density = draw(st.sampled_from([0.5, 1.0]))
    return random_factor_mdp(np.random.default_rng(seed), S, A, d, n, gamma, density)
