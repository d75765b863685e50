"""``tcmdp sweep``: grids of runs trained, evaluated and reported on Ray (a local instance or a cluster)."""

from tcmdp.deep.sweep.presets import PRESETS
from tcmdp.deep.sweep.spec import Grid, SweepRun, SweepSpec, spec_from_toml

__all__ = ["PRESETS", "Grid", "SweepRun", "SweepSpec", "spec_from_toml"]
