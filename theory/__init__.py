"""Exact operators and solvers on finite parametric MDPs (depends on ``tcmdp`` only)."""
