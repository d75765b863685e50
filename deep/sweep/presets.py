"""The sweep presets: ``demo`` (minutes), ``pendulum`` (the paper's protocol on Pendulum-v1, under 2 hours on 2 cores)
and ``paper`` (the paper's sweep: 5 MuJoCo envs x 12 methods x 10 seeds at 5M steps).

Radii follow the paper ("Time-Constrained Robust MDPs", arXiv:2406.08395): the TC methods train at
L = 0.001 (section 5: the fixed adversaries' L = 0.1 "is 100 times larger than in our training methods"),
measured in raw physical units as its released code does (an L-inf box of half-width L per dimension).
"""

from __future__ import annotations

from tcmdp.deep.methods import METHODS
from tcmdp.deep.sweep.spec import Grid, SweepSpec

PAPER_RADIUS = {"radius": 0.001, "radius_units": "raw"}
TC_ABLATION = ("TC-RARL", "Oracle-TC-RARL", "TC-M2TD3", "Oracle-TC-M2TD3")

# One method of each family, one seed, 5k training steps and small evaluations: every stage of the pipeline runs
# (training, the three protocols, the report) in minutes on two cores. The numbers show the pipeline works, not
# the paper's claims: at this budget the agents have not finished learning.
DEMO = SweepSpec(
    name="demo",
    grids=(
        Grid(
            "main",
            envs=("Pendulum-v1",),
            methods=("TD3", "M2TD3", "TC-M2TD3", "Oracle-TC-RARL"),
            seeds=(0,),
            train={"steps": 5000, "checkpoint_every": 2500, "log_every": 500},
            td3={"learning_starts": 1000},
        ),
    ),
    eval={
        "grid_size": 5,
        "episodes": 2,
        "n_envs": 10,
        "horizon": 200,
        "fixed_episodes": 3,
        "adversary_steps": 1000,
    },
)

# The paper's protocol (its appendix): 5M steps per run, a 10^3 static grid x 5 episodes, 10 x 1000-step
# episodes per fixed adversary, a 5M-step TC evaluation adversary at L = 0.001.
PAPER = SweepSpec(
    name="paper",
    grids=(
        Grid(
            "main",
            envs=("Ant-v5", "HalfCheetah-v5", "Hopper-v5", "HumanoidStandup-v5", "Walker2d-v5"),
            methods=tuple(METHODS),
            seeds=tuple(range(10)),
            train={"steps": 5_000_000, "checkpoint_every": 100_000, "log_every": 5_000, **PAPER_RADIUS},
            td3={"learning_starts": 25_000},
        ),
    ),
    eval={
        "grid_size": 10,
        "episodes": 5,
        "n_envs": 50,
        "horizon": 1000,
        "fixed_episodes": 10,
        "adversary_steps": 5_000_000,
        "adversary_radius": 0.001,
    },
)

# The paper's protocol on Pendulum-v1 (2-D Psi: mass, length in [0.5, 2]), sized by measurement on the 2-core
# machine:
# - training budget: TD3 (learning_starts 1000) reaches Pendulum's plateau at 7k-9k steps. The mean return of
#   5 training episodes per 1000 steps, two seeds through this sweep: -1101, -1447, -1464, -1287, -908, -504,
#   -313, -238 (8k), -383, -489 and -1271, -1568, -1424, -1342, -1289, -1218, -649, -185 (8k), -127, -225; an
#   earlier single run: -956, -523, -193 at 5k-7k, then -124 .. -435 (flat within noise) over 8k-17k. 8k steps.
# - TC worst-case adversary (L = 0.001) against a TD3 agent: the agent's return in windows of 2000 steps was
#   -326, -444, -446, -279, -350, flat after the first window or two. 2000 steps.
# - static grid 10 x 10 x 5 episodes (in shards of 20 points), the five fixed adversaries x 10 episodes.
# Wall time, measured through the local sweep (2 Ray workers, torch on 1 thread each, the machine shared with
# low-priority jobs part of the time): worker-seconds per run, training and its three protocols together, TD3 187,
# DR 209, M2TD3 176, Oracle-M2TD3 173, RARL 454, Oracle-RARL 385, TC-RARL 360, Stacked-TC-RARL 325,
# Oracle-TC-RARL 372, TC-M2TD3 282, Stacked-TC-M2TD3 221, Oracle-TC-M2TD3 238: 3380 per seed of the 12 methods,
# so about 2.7 hours for the whole preset on 2 cores (5 seeds and the 8 ablation runs), over the 2-hour goal.
# The estimate before the run (1.4 h) took TD3's speed on an idle machine alone (128 env-steps/s); two workers
# side by side learn at about 60 env-steps/s each. Cut to fit: training 8k steps and the adversary 2000 steps (the
# paper: 5M each; the curves above are flat by then), the radius ablation to one seed (seed 0) at the two extra
# radii; the three protocols keep the paper's sizes. Trainings run in waves of seeds, so a sweep stopped early
# has every method at the same number of seeds.
PENDULUM = SweepSpec(
    name="pendulum",
    grids=(
        Grid(
            "main",
            envs=("Pendulum-v1",),
            methods=tuple(METHODS),
            seeds=tuple(range(5)),
            train={"steps": 8000, "checkpoint_every": 2000, "log_every": 1000, **PAPER_RADIUS},
            td3={"learning_starts": 1000},
        ),
        Grid(
            "radius-ablation",
            envs=("Pendulum-v1",),
            methods=TC_ABLATION,
            seeds=(0,),
            train={
                "steps": 8000,
                "checkpoint_every": 2000,
                "log_every": 1000,
                "radius": [0.001, 0.01, 0.1],
                "radius_units": "raw",
            },
            td3={"learning_starts": 1000},
        ),
    ),
    eval={
        "grid_size": 10,
        "episodes": 5,
        "n_envs": 20,
        "horizon": 200,
        "fixed_episodes": 10,
        "adversary_steps": 2000,
        "adversary_radius": 0.001,
    },
)

PRESETS: dict[str, SweepSpec] = {"demo": DEMO, "pendulum": PENDULUM, "paper": PAPER}
