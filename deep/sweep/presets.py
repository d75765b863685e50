"""The sweep presets: ``demo`` (a few minutes), ``pendulum`` (the paper's protocol on Pendulum-v1, on a small
budget), ``hopper`` (six methods on Hopper-v5 at one equal 200k budget) and ``paper`` (the paper's sweep: 5
MuJoCo envs x 12 methods x 10 seeds at 5M steps).

Radii follow the paper ("Time-Constrained Robust MDPs", arXiv:2406.08395): the TC methods train at
L = 0.001 (section 5: the fixed adversaries' L = 0.1 "is 100 times larger than in our training methods"),
measured in raw physical units as its released code does (an L-inf box of half-width L per dimension).
Pendulum-v1 is not in the paper: its preset trains and evaluates at the radius whose reach per episode matches
the paper's (:func:`matched_radius`), and ``pendulum-paper-radius`` keeps 0.001 raw.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np

from tcmdp import Ball, param_space
from tcmdp.deep.methods import METHODS
from tcmdp.deep.sweep.spec import Grid, SweepSpec, spec_from_toml

PAPER_RADIUS = {"radius": 0.001, "radius_units": "raw"}
PAPER_ENVS = ("Ant-v5", "HalfCheetah-v5", "Hopper-v5", "HumanoidStandup-v5", "Walker2d-v5")


def matched_radius(env: str) -> float:
    """The normalised L-inf radius at which one episode of ``env`` lets nature cross the fraction of each range
    that the paper's radius (0.001 raw) lets it cross in one episode of the paper's envs, taking the median over
    their 15 parameters (:meth:`tcmdp.Ball.reach`; docs/protocol.md#a-radius-that-means-the-same-on-every-env).

    With ``T`` the episode's length and ``m`` that median reach, ``L = m / T`` (a normalised step of L moves every
    parameter by L of its range), given to 3 significant digits.

    Parameters
    ----------
    env
        A name of ``tcmdp.ENV_NAMES``.

    Returns
    -------
    float
        L in normalised units.
    """
    paper = Ball(PAPER_RADIUS["radius"], units=PAPER_RADIUS["radius_units"])
    reach = np.concatenate([paper.reach(param_space(e), gym.spec(e).max_episode_steps) for e in PAPER_ENVS])
    return float(f"{np.median(reach) / gym.spec(env).max_episode_steps:.3g}")


PENDULUM_L = matched_radius("Pendulum-v1")
PENDULUM_RADIUS = {"radius": PENDULUM_L, "radius_units": "normalized"}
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
            envs=PAPER_ENVS,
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
        "adversary_units": "raw",
    },
)

# The paper's protocol on Pendulum-v1 (2-D Psi: mass, length in [0.5, 2]) with the paper's ten seeds, the training
# and the TC adversary cut to budgets measured on Pendulum-v1 (docs/protocol.md#deviations-on-pendulum-v1: the
# training budgets from the pendulum-budget sweep, the adversary's cap and random steps from the worst-case check).
# The three protocols keep the paper's sizes; the radius is the one whose reach per episode matches the paper's
# (matched_radius), and the radius ablation runs one seed at 10 and 100 times it. Trainings run in waves of seeds,
# so a sweep stopped early has every method at the same number of seeds; '--seeds 0-2 --grids main,40k,60k' is one
# wave. An agent is kept every 1000 steps, as in pendulum-budget, whose runs are this study's seeds 0-2 (same
# configs, trained once).
PENDULUM_STEPS = 20_000
# Where each method's held-out curve is flat (docs/pendulum_budget.md); the others are flat by PENDULUM_STEPS.
PENDULUM_BUDGETS = {"Stacked-TC-M2TD3": 40_000, "M2TD3": 60_000, "Oracle-RARL": 60_000}
PENDULUM_TRAIN = {"checkpoint_every": 1000, "log_every": 500, **PENDULUM_RADIUS}
PENDULUM_TD3 = {"learning_starts": 1000}


def _pendulum_grids(seeds: tuple[int, ...]) -> tuple[Grid, ...]:
    """The study's training grids over ``seeds``: one per budget, every method at its own, in one report."""
    budgets = {m: PENDULUM_BUDGETS.get(m, PENDULUM_STEPS) for m in METHODS}
    grids = []
    for steps in sorted(set(budgets.values())):
        grids.append(
            Grid(
                "main" if steps == PENDULUM_STEPS else f"{steps // 1000}k",
                envs=("Pendulum-v1",),
                methods=tuple(m for m in METHODS if budgets[m] == steps),
                seeds=seeds,
                train={"steps": steps, **PENDULUM_TRAIN},
                td3=PENDULUM_TD3,
                report=None if steps == PENDULUM_STEPS else "main",
            )
        )
    return tuple(grids)


PENDULUM = SweepSpec(
    name="pendulum",
    grids=(
        *_pendulum_grids(tuple(range(10))),
        Grid(
            "radius-ablation",
            envs=("Pendulum-v1",),
            methods=TC_ABLATION,
            seeds=(0,),
            train={
                "steps": PENDULUM_STEPS,
                **PENDULUM_TRAIN,
                "radius": [PENDULUM_L, float(f"{10 * PENDULUM_L:.3g}"), float(f"{100 * PENDULUM_L:.3g}")],
            },
            td3=PENDULUM_TD3,
        ),
    ),
    eval={
        "grid_size": 10,
        "episodes": 5,
        "n_envs": 20,
        "horizon": 200,
        "fixed_episodes": 10,
        "adversary_steps": 30_000,
        "adversary_learning_starts": 1000,
        "adversary_radius": PENDULUM_L,
        "adversary_units": "normalized",
        # The TC episodes are the static protocol's first episode at each grid point: the zero nature's returns
        # are then the static protocol's, and the TC worst case is never above the static value of its episodes.
        "adversary_start_grid": 10,
        "adversary_episodes": 1,
        # The natures the archived answer was evaluated with (paper_figures/results/pendulum), kept so that its
        # commands reproduce it; at this radius horizon and search find far more harm (docs/tc_natures.md).
        "natures": "learned,planning,zero",
    },
)


def _at_papers_radius(spec: SweepSpec, name: str) -> SweepSpec:
    """``spec`` with every training and the TC evaluation at the paper's 0.001 raw (its radius ablation at
    0.001, 0.01 and 0.1 raw, as the paper's ten-fold steps)."""
    grids = []
    for grid in spec.grids:
        radius = [0.001, 0.01, 0.1] if isinstance(grid.train.get("radius"), list) else PAPER_RADIUS["radius"]
        grids.append(dataclasses.replace(grid, train={**grid.train, "radius": radius, "radius_units": "raw"}))
    paper_eval = {"adversary_radius": PAPER_RADIUS["radius"], "adversary_units": PAPER_RADIUS["radius_units"]}
    return dataclasses.replace(spec, name=name, grids=tuple(grids), eval={**spec.eval, **paper_eval})


# The pendulum preset at the paper's radius in raw units (an earlier pilot answer ran it with 8k training steps,
# 3-5 seeds and a 2000-step adversary).
PENDULUM_PAPER_RADIUS = _at_papers_radius(PENDULUM, "pendulum-paper-radius")

# What chose the pendulum preset's training budgets (benchmarks/training_budget.py): the study's training grids
# at three seeds, no protocol. The budget script scores every kept agent (one each 1000 steps) on held-out
# episodes (docs/pendulum_budget.md says which methods are flat, and when).
PENDULUM_BUDGET = SweepSpec(name="pendulum-budget", grids=_pendulum_grids((0, 1, 2)), eval={}, protocols=())

# The first MuJoCo study: Hopper-v5 with the paper's uncertainty set and training radius (0.001 raw), six methods
# (the M2TD3 family and its baselines; the RARL family is a later wave), seeds 0-4 paired, every method at one
# equal budget. HOPPER_STEPS is 200k: the most the study's cost allows at five seeds (its first wave's held-out
# curve, benchmarks/training_budget.py, says which methods are still rising there); the paper's learning_starts
# (25k) stays. The protocols are cut to this machine (docs/protocol.md#sizes-on-hopper-v5): a 5^3 static grid x
# 1 episode, 5 episodes per fixed adversary, and the TC worst case over 10 episodes from psi_0 ~ U(Psi), every
# nature played (the learned adversary trained for at most 50k steps).
HOPPER_METHODS = ("TD3", "DR", "M2TD3", "TC-M2TD3", "Oracle-TC-M2TD3", "Stacked-TC-M2TD3")
HOPPER_STEPS = 200_000
HOPPER_TRAIN = {"steps": HOPPER_STEPS, "checkpoint_every": 20_000, "log_every": 5_000, **PAPER_RADIUS}


def _hopper_grid(seeds: tuple[int, ...]) -> Grid:
    """The Hopper-v5 study's training grid over ``seeds``."""
    return Grid(
        "main",
        envs=("Hopper-v5",),
        methods=HOPPER_METHODS,
        seeds=seeds,
        train=HOPPER_TRAIN,
        td3={"learning_starts": 25_000},
    )


HOPPER = SweepSpec(
    name="hopper",
    grids=(_hopper_grid(tuple(range(5))),),
    eval={
        "grid_size": 5,
        "episodes": 1,
        "n_envs": 25,
        "horizon": 1000,
        "fixed_episodes": 5,
        "adversary_steps": 50_000,
        "adversary_learning_starts": 5_000,
        "adversary_radius": PAPER_RADIUS["radius"],
        "adversary_units": PAPER_RADIUS["radius_units"],
        "adversary_episodes": 10,
    },
)

# What chose the hopper preset's budget (benchmarks/training_budget.py): its first wave, seed 0, no protocol; its
# runs are the study's seed-0 runs (same configs, trained once), an agent kept every 20k steps.
HOPPER_BUDGET = SweepSpec(name="hopper-budget", grids=(_hopper_grid((0,)),), eval={}, protocols=())

PRESETS: dict[str, SweepSpec] = {
    "demo": DEMO,
    "pendulum": PENDULUM,
    "pendulum-budget": PENDULUM_BUDGET,
    "pendulum-paper-radius": PENDULUM_PAPER_RADIUS,
    "hopper": HOPPER,
    "hopper-budget": HOPPER_BUDGET,
    "paper": PAPER,
}


def load_spec(name: str) -> SweepSpec:
    """A preset by name, or the spec of a TOML file."""
    if name in PRESETS:
        return PRESETS[name]
    path = Path(name)
    if not path.is_file():
        raise ValueError(f"spec {name!r} is neither a preset ({', '.join(PRESETS)}) nor a TOML file")
    return spec_from_toml(path)
