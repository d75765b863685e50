"""Which solver ``solve(method="auto")`` uses on one grid, and the table of solvers by name."""

from __future__ import annotations

import numpy as np

from tcmdp.theory.formulations import Formulation
from tcmdp.theory.solvers.mpi import safeguarded_mpi
from tcmdp.theory.solvers.pi import PIConfig, policy_iteration
from tcmdp.theory.solvers.vi import value_iteration

SOLVERS = {"vi": value_iteration, "mpi": safeguarded_mpi, "pi": policy_iteration}


AUTO_PI_GAMMA = 0.995  # solve's "auto" uses policy iteration from this discount on, on chains an LU solves (see solve)
AUTO_PI_MAX_G = 25  # ... and psi grids this small: nature's moves couple the psi layers, which fills the LU in


def auto_method(problem: Formulation, config: object = None) -> str:
    """The solver ``solve(method="auto")`` uses on one grid: ``"pi"`` at ``gamma >= AUTO_PI_GAMMA`` on an LU-sized
    chain over at most ``AUTO_PI_MAX_G`` psi points, else ``"mpi"``.

    An LU's cost does not depend on gamma, while the sweeps and backups of MPI grow like ``1 / (1 - gamma)``; but
    nature's moves couple the psi layers and fill the LU in, so policy iteration wins only near gamma = 1 on small
    chains over few psi points (docs/theory.md gives the measurements behind both bounds).

    Parameters
    ----------
    problem : Formulation
        The robust formulation.
    config : PIConfig or MPIConfig, optional
        The ``config=`` given to :func:`tcmdp.theory.solvers.solve`: a :class:`PIConfig`'s ``direct_below`` sets
        what an LU-sized chain is (default ``PIConfig.direct_below``).

    Returns
    -------
    str
        A key of ``SOLVERS``.
    """
    direct_below = config.direct_below if isinstance(config, PIConfig) else PIConfig.direct_below
    small = int(np.prod(problem.shape)) < direct_below and problem.mdp.G <= AUTO_PI_MAX_G
    return "pi" if problem.gamma >= AUTO_PI_GAMMA and small else "mpi"
