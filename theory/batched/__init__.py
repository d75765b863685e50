"""The exact operators of :mod:`tcmdp.theory`, batched over thousands of equal-shape models with jax (float64).

Needs the ``jax`` extra (``pip install 'tcmdp[jax]'``); the rest of :mod:`tcmdp.theory` works without it, and
this package is imported explicitly (``from tcmdp.theory.batched import ...``)::

    import numpy as np
    from tcmdp import Ball
    from tcmdp.theory.batched import random_factor_batch, solve_batch, start_values

    batch = random_factor_batch(np.random.default_rng(0), 10_000, n_states=5, n_psi=9)
    tc = solve_batch(batch, "tc", tol=1e-8, ball=Ball(0.25))     # every model to ||v - v*||_inf <= 1e-8
    start_values(batch, tc.v)                                     # J per model, worst psi_0

- models: :class:`ModelBatch` (``B x G x S x A x S`` kernels, ``B x G x S x A`` rewards, :meth:`ModelBatch.model`
  gives one as a :class:`tcmdp.theory.ParametricMDP`), the seeded ensembles :func:`random_factor_batch`,
  :func:`river_swim_batch`, :func:`machine_replacement_batch`;
- backups and the safeguarded solve (:mod:`tcmdp.theory.batched.operators`): :func:`backup_batch`, :func:`solve_batch`
  for ``FORMULATIONS`` (nominal, psi-rect, TC, sa-rect L1, static), :func:`start_values`,
  :func:`covering_l1_budget_batch`, :func:`neighbour_table`;
- Theorem 2 (:mod:`tcmdp.theory.batched.lipschitz`): :func:`lipschitz_constants_batch`,
  :func:`robust_theorem2_batch`.
"""

from tcmdp.extras import require_extra

require_extra("jax", "tcmdp.theory.batched")

from tcmdp.theory.batched.ensembles import (  # noqa: E402  (after the extra's check)
    ModelBatch,
    machine_replacement_batch,
    random_factor_batch,
    river_swim_batch,
)
from tcmdp.theory.batched.lipschitz import (  # noqa: E402
    BatchTheorem2,
    lipschitz_constants_batch,
    robust_theorem2_batch,
)
from tcmdp.theory.batched.operators import (  # noqa: E402
    FORMULATIONS,
    BatchSolution,
    backup_batch,
    covering_l1_budget_batch,
    neighbour_table,
    solve_batch,
    start_values,
    tol_floor_batch,
    value_shape,
)

__all__ = [
    "FORMULATIONS",
    "BatchSolution",
    "BatchTheorem2",
    "ModelBatch",
    "backup_batch",
    "covering_l1_budget_batch",
    "lipschitz_constants_batch",
    "machine_replacement_batch",
    "neighbour_table",
    "random_factor_batch",
    "river_swim_batch",
    "robust_theorem2_batch",
    "solve_batch",
    "start_values",
    "tol_floor_batch",
    "value_shape",
]
