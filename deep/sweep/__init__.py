"""``tcmdp sweep``: grids of runs trained, evaluated and reported on Ray (a local instance or a cluster).

Installed by the ``sweep`` extra (``pip install 'tcmdp[sweep]'``); without it this import fails naming the extra.
"""

from tcmdp.extras import require_extra

require_extra("sweep", "tcmdp.deep.sweep")

# After the extra's check, so that a missing Ray is named before anything imports it.
from tcmdp.deep.sweep.presets import PRESETS  # noqa: E402
from tcmdp.deep.sweep.spec import Grid, SweepRun, SweepSpec, spec_from_toml  # noqa: E402

__all__ = ["PRESETS", "Grid", "SweepRun", "SweepSpec", "spec_from_toml"]
