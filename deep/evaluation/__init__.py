"""The paper's evaluation protocols (docs/design.md#evaluation-protocols), ``tcmdp evaluate``.

- :mod:`tcmdp.deep.evaluation.static`: psi fixed per episode on a ``n^d`` grid; worst case and average.
- :mod:`tcmdp.deep.evaluation.fixed`: the five fixed adversaries (schedules) with L = 0.1.
- :mod:`tcmdp.deep.evaluation.tc_worst`: the lowest return over natures that move psi inside a small ball
  (:mod:`tcmdp.deep.evaluation.natures`): a TD3 adversary trained against the frozen agent, and
  :mod:`tcmdp.deep.evaluation.planning`, a lookahead in the simulator.

Each writes ``RUN_DIR/eval/<protocol>.json`` and resumes on its own from partial results.
"""
