"""Exact operators and solvers on finite parametric MDPs (depends on ``tcmdp`` only; never on ``deep``).

Typical use::

    from tcmdp import Ball
    from tcmdp.theory import TC, PsiRect, make_pendulum, solve, start_value

    mdp = make_pendulum()                       # Pendulum-v1 dynamics, psi = (mass, length), 11x11 psi grid
    res = solve(TC(mdp, Ball(0.1)), tol=1e-6)   # oracle TC value v[g, s], ||v - v*||_inf <= 1e-6
    start_value(mdp, res.v)                     # value at the start distribution, worst initial psi

Public API:

- model: :class:`ParametricMDP` (dense or block-diagonal CSR kernel, validated on construction), with the
  :class:`Coarsening` a model may offer for grid refinement;
- operators (pure functions, :mod:`tcmdp.theory.operators`): :func:`bellman`, :func:`policy_bellman`, :func:`psi_rect`,
  :func:`tc` (timings ``"sa"``/``"s"``), :func:`tc_policy`, :func:`sa_rect` (L1 / KL), with the inner solvers
  :func:`l1_worst`, :func:`kl_worst`, :func:`matrix_game` and :class:`PsiNeighbourhood` (the min-filter);
- formulations for the solvers: :class:`PerPsi` (nominal at every psi; "static" is its min over psi),
  :class:`PsiRect`, :class:`TC`, :class:`SaRect`, and :func:`covering_l1_budget`;
- solvers (:mod:`tcmdp.theory.solvers`): :func:`solve` (grid refinement where the model offers a coarser grid,
  :func:`solve_refined`, then per grid :func:`safeguarded_mpi` or, on small chains at gamma >= 0.995,
  :func:`policy_iteration`), :func:`value_iteration`, :func:`policy_value` (exact policy evaluation, per psi),
  :func:`evaluate_chain`;
- worst-case values of the paper's agents (:mod:`tcmdp.theory.worst_case`): :func:`worst_case_oracle`,
  :func:`worst_case_vanilla`, :func:`worst_case_stacked`, :func:`start_value`;
- policy search (:mod:`tcmdp.theory.policy_search`): :func:`best_vanilla_policy`, :func:`best_stacked_policy`;
- Lipschitz tools (Theorem 2): :func:`lipschitz_constants`, :func:`lipschitz_prime`,
  :func:`random_lipschitz_sequence`, :func:`model_sequence`, :func:`theorem2_check` (a given sequence) and
  :func:`robust_theorem2_check` (the robust objective ``J^R``, nature's worst time-constrained sequence);
- models: :func:`make_pendulum` (+ :class:`PendulumConfig`, :class:`PendulumGrid`, :func:`tabular_policy` to
  turn a Pendulum-v1 policy into a tabular one), :func:`random_factor_mdp`, :func:`river_swim`,
  :func:`machine_replacement`;
- batched over thousands of equal-shape models with jax (the ``jax`` extra, imported on its own as
  ``from tcmdp.theory.batched import ...``): :mod:`tcmdp.theory.batched`.
"""

from tcmdp.theory.formulations import TC, PerPsi, PsiRect, SaRect, covering_l1_budget
from tcmdp.theory.inner import PaddedRows, kl_worst, l1_worst, matrix_game
from tcmdp.theory.lipschitz import (
    MDPSequence,
    RobustTheorem2Check,
    Theorem2Check,
    lipschitz_constants,
    lipschitz_prime,
    model_sequence,
    random_lipschitz_sequence,
    robust_theorem2_check,
    theorem2_check,
)
from tcmdp.theory.mdp import Coarsening, ParametricMDP
from tcmdp.theory.models import (
    PendulumConfig,
    PendulumGrid,
    machine_replacement,
    make_pendulum,
    random_factor_mdp,
    river_swim,
    tabular_policy,
)
from tcmdp.theory.neighbourhood import PsiNeighbourhood
from tcmdp.theory.operators import bellman, policy_bellman, psi_rect, sa_rect, tc, tc_policy
from tcmdp.theory.policy_search import PolicySearch, best_stacked_policy, best_vanilla_policy
from tcmdp.theory.solvers import (
    MPIConfig,
    PIConfig,
    SolveResult,
    evaluate_chain,
    policy_iteration,
    policy_value,
    safeguarded_mpi,
    solve,
    solve_refined,
    value_iteration,
)
from tcmdp.theory.worst_case import StackedValue, start_value, worst_case_oracle, worst_case_stacked, worst_case_vanilla

__all__ = [
    "Coarsening",
    "MDPSequence",
    "MPIConfig",
    "PaddedRows",
    "ParametricMDP",
    "PendulumConfig",
    "PendulumGrid",
    "PIConfig",
    "PerPsi",
    "PolicySearch",
    "PsiNeighbourhood",
    "PsiRect",
    "RobustTheorem2Check",
    "SaRect",
    "SolveResult",
    "StackedValue",
    "TC",
    "Theorem2Check",
    "bellman",
    "best_stacked_policy",
    "best_vanilla_policy",
    "covering_l1_budget",
    "evaluate_chain",
    "kl_worst",
    "l1_worst",
    "lipschitz_constants",
    "lipschitz_prime",
    "machine_replacement",
    "make_pendulum",
    "matrix_game",
    "model_sequence",
    "policy_bellman",
    "policy_iteration",
    "policy_value",
    "psi_rect",
    "random_factor_mdp",
    "random_lipschitz_sequence",
    "river_swim",
    "robust_theorem2_check",
    "sa_rect",
    "safeguarded_mpi",
    "solve",
    "solve_refined",
    "start_value",
    "tabular_policy",
    "tc",
    "tc_policy",
    "theorem2_check",
    "value_iteration",
    "worst_case_oracle",
    "worst_case_stacked",
    "worst_case_vanilla",
]
