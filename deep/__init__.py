"""MuJoCo environments, the time-constrained game and TD3-family agents (depends on ``tcmdp`` only)."""
