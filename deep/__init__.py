"""MuJoCo environments, the time-constrained game and TD3-family agents (depends on ``tcmdp`` only).

Installed by the ``deep`` extra (``pip install 'tcmdp[deep]'``); without it this import fails naming the extra.
"""

from tcmdp.extras import require_extra

require_extra("deep", "tcmdp.deep")
