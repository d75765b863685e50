"""The twelve methods, in one place: what each means and how the trainer drives the game for it.

:data:`METHODS` is the one registry of method names (the trainer, the command lines and the report's rows all
derive from it) and :func:`resolve_method` the one lookup of a name. Plain data: importing it needs no torch.

Every method is the TD3 core (:mod:`tcmdp.deep.agents.td3`) plus, depending on its ``family``:

- ``td3``: nothing more. The env's psi is fixed per episode by the psi_0 rule (``nature="none"``).
- ``m2td3``: Tanabe et al. 2022. Critic ``Q(o, a, omega)``; ``hatomega_num`` candidate omegas with worst-case
  selection, selection probabilities and restarts; the agent picks each episode's omega through
  ``reset(options={"psi": omega})`` (:mod:`tcmdp.deep.agents.m2td3`).
- ``rarl``: Pinto et al. 2017 on TD3. A second TD3 (the adversary, reward ``-r``) plays nature's action
  ``x_t`` from ``(s_t, a_t, u_t)``; protagonist and adversary take alternating gradient steps
  (:mod:`tcmdp.deep.agents.rarl`). Under ``nature="rarl"`` x_t sets psi_{t+1} anywhere in Psi; under ``nature="tc"``
  it moves psi by at most L (TC-RARL).
- ``tc-m2td3``: critic ``Q(o, a, psi_{t+1})``; an adversary actor ``pi_bar(s, a, psi) -> b`` trained to minimise
  ``Q(o, a, project(psi + b))`` through that critic (:mod:`tcmdp.deep.agents.tc_m2td3`).

``variant`` is the agent's observation (docs/design.md#observations): vanilla ``s_t``, stacked
``[s_t, s_{t-1}, a_{t-1}]``, oracle ``[s_t, u_t]``. The adversary always observes ``(s_t, a_t, u_t)``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Method:
    name: str
    family: str  # "td3" | "m2td3" | "rarl" | "tc-m2td3"
    nature: str  # the make_env nature: "none" | "rarl" | "tc"
    psi0: str  # the make_env psi_0 rule
    variant: str  # the make_env observation variant
    batch_size: int  # the default of the method's hyper-parameter table
    meaning: str


def _tc(family: str, base: str) -> dict[str, Method]:
    adversary = "a TD3 adversary with its own critic" if family == "rarl" else "an adversary trained through Q"
    out = {}
    for variant, prefix in (("vanilla", ""), ("stacked", "Stacked-"), ("oracle", "Oracle-")):
        name = f"{prefix}{base}"
        out[name] = Method(
            name,
            family,
            "tc",
            "uniform",
            variant,
            256,
            f"{variant} agent; nature moves psi by ||b|| <= L per step, played by {adversary}",
        )
    return out


METHODS: dict[str, Method] = {
    "TD3": Method("TD3", "td3", "none", "nominal", "vanilla", 256, "TD3 trained at the nominal psi only"),
    "DR": Method("DR", "td3", "none", "uniform", "vanilla", 256, "domain randomisation: psi ~ U(Psi) per episode"),
    "M2TD3": Method("M2TD3", "m2td3", "none", "uniform", "vanilla", 100, "max-min TD3, omega chosen per episode"),
    "Oracle-M2TD3": Method(
        "Oracle-M2TD3", "m2td3", "none", "uniform", "oracle", 100, "M2TD3 whose agent observes u = normalize(psi)"
    ),
    "RARL": Method("RARL", "rarl", "rarl", "uniform", "vanilla", 256, "adversary sets any psi in Psi every step"),
    "Oracle-RARL": Method("Oracle-RARL", "rarl", "rarl", "uniform", "oracle", 256, "RARL whose agent observes u"),
    **_tc("rarl", "TC-RARL"),
    **_tc("tc-m2td3", "TC-M2TD3"),
}
FAMILIES = ("td3", "m2td3", "rarl", "tc-m2td3")
VARIANTS = ("vanilla", "stacked", "oracle")
_PREFIX = {"vanilla": "", "stacked": "Stacked-", "oracle": "Oracle-"}
# The time-constrained methods by their vanilla name, which a variant turns into the stacked or oracle one.
TC_BASES = tuple(name for name, m in METHODS.items() if m.nature == "tc" and m.variant == "vanilla")
_BY_LOWER = {name.lower(): name for name in METHODS}


def _table_order() -> tuple[str, ...]:
    by = lambda keep: [n for n, m in METHODS.items() if keep(m)]  # noqa: E731
    oracle = sorted(by(lambda m: m.variant == "oracle"))
    stacked = sorted(by(lambda m: m.variant == "stacked"))
    tc = sorted(by(lambda m: m.variant == "vanilla" and m.nature == "tc"))
    return (*oracle, *stacked, *tc, *by(lambda m: m.variant == "vanilla" and m.nature != "tc"))


# The paper's table rows: the methods that observe psi first (by name), then stacked and vanilla TC, then the
# baselines TD3, DR, M2TD3, RARL.
TABLE_ORDER = _table_order()


def resolve_method(method: str, variant: str | None = None) -> Method:
    """The method of a name, in any letter case (``"td3"`` is ``"TD3"``).

    Parameters
    ----------
    method
        A key of :data:`METHODS`, or a TC base name (``"TC-RARL"``, ``"TC-M2TD3"``) to combine with ``variant``.
    variant
        ``"vanilla"``, ``"stacked"`` or ``"oracle"``; ``None`` keeps the method's own.

    Returns
    -------
    Method
        Its entry of :data:`METHODS`. An unknown name raises ``ValueError`` listing the valid ones; so does a
        variant that contradicts the method.
    """
    if variant is not None and variant not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
    name = _BY_LOWER.get(method.lower()) if isinstance(method, str) else None
    if name is None:
        raise ValueError(f"method must be one of {list(METHODS)} (any letter case), got {method!r}")
    if name in TC_BASES and variant is not None:
        name = _PREFIX[variant] + name
    spec = METHODS[name]
    if variant is not None and variant != spec.variant:
        raise ValueError(f"method {name!r} has variant {spec.variant!r}, got variant={variant!r}")
    return spec
