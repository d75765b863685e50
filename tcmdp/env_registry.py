"""The benchmark envs and their uncertainty sets (the paper's appendix table; docs/design.md#uncertainty-sets).

``PARAM_SPACES`` is the one registry of env names: ``ENV_NAMES``, the envs ``tcmdp.deep.envs`` builds, their
MuJoCo targets and the report's column order all derive from its keys. Pure data, shared by ``theory`` (the
discretised pendulum) and ``deep`` (the MuJoCo envs), so that theory and deep agree on what psi means. The names
are the parameters' physical meaning; ``tcmdp.deep.envs`` maps each to MuJoCo body and geom names.
"""

from __future__ import annotations

from tcmdp.space import ParamSpace

PARAM_SPACES: dict[str, ParamSpace] = {
    "Ant-v5": ParamSpace(
        ["torso_mass", "front_left_leg_mass", "front_right_leg_mass"],
        [0.1, 0.01, 0.01],
        [3.0, 3.0, 3.0],
        [0.33, 0.04, 0.06],
    ),
    "HalfCheetah-v5": ParamSpace(
        ["world_friction", "torso_mass", "back_thigh_mass"],
        [0.1, 0.1, 0.1],
        [4.0, 7.0, 3.0],
        [0.4, 6.36, 1.53],
    ),
    # The paper lists the Hopper torso's reference mass as 3.53 (MuJoCo's default), outside its
    # own box [0.1, 3.0]. We keep the published box, so evaluation grids match the paper, and
    # take the nominal as the projection of 3.53 onto it: 3.0.
    "Hopper-v5": ParamSpace(
        ["world_friction", "torso_mass", "thigh_mass"],
        [0.1, 0.1, 0.1],
        [3.0, 3.0, 4.0],
        [1.00, 3.0, 3.93],
    ),
    "HumanoidStandup-v5": ParamSpace(
        ["torso_mass", "right_foot_mass", "left_thigh_mass"],
        [0.1, 0.1, 0.1],
        [16.0, 5.0, 8.0],
        [8.32, 1.77, 4.53],
    ),
    "Walker2d-v5": ParamSpace(
        ["world_friction", "torso_mass", "thigh_mass"],
        [0.1, 0.1, 0.1],
        [4.0, 5.0, 6.0],
        [0.7, 3.53, 3.93],
    ),
    # Our choice (the paper has no pendulum table): mass and length from half to twice the
    # nominal 1.0. At (2, 2) the torque's effect 3 / (m l^2) is 8x weaker than nominal, so a
    # policy trained at the nominal visibly degrades at that corner.
    "Pendulum-v1": ParamSpace(["mass", "length"], [0.5, 0.5], [2.0, 2.0], [1.0, 1.0]),
}


ENV_NAMES: tuple[str, ...] = tuple(PARAM_SPACES)


def param_space(name: str) -> ParamSpace:
    """The uncertainty set of a benchmark.

    Parameters
    ----------
    name
        A name of ``ENV_NAMES`` (the gymnasium id of the unmodified env, e.g. ``"Hopper-v5"``).

    Returns
    -------
    ParamSpace
        Its box Psi with the nominal point.
    """
    if name not in PARAM_SPACES:
        raise ValueError(f"env must be one of {sorted(PARAM_SPACES)}, got {name!r}")
    return PARAM_SPACES[name]
