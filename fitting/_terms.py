"""The model-term library: baseline terms (the Note's Eqs. 6-7) and named effects.

Every dynamic term adds ``sign * p * q(t) * g(x)`` to alpha'' or beta'', where ``p`` is one
parameter, ``g`` a regressor of the state ``x = [alpha, alpha_dot, beta, beta_dot]`` and
``q(t) = 1 + r t`` when the term scales with dynamic pressure and ``dynamic_pressure_drift``
is in the model (1 otherwise); in a fit, t counts from each record's first sample. The
regressor kinds below and their derivatives are all the integrator needs, so an effect made
of existing kinds is one table entry here, and a new kind is one more branch of
:func:`regressor`; neither touches the integrator or the estimator.
Measurement-side effects change the recorded angles instead (``output`` effects).
"""

from dataclasses import dataclass

import numpy as np

# Regressor kinds g(x_v, delta^2); x_v is the state component the term reads.
CONST = 0  # 1
LIN = 1  # x_v
D2LIN = 2  # delta^2 x_v
ABSLIN = 3  # x_v |x_v|
TANH = 4  # tanh(x_v / width): a smooth sign(x_v)

ALPHA, ALPHA_DOT, BETA, BETA_DOT = range(4)
STATE_NAMES = ("alpha", "alpha_dot", "beta", "beta_dot")


def regressor(kind, xv, d2, width):
    """Regressor g and its partial derivatives.

    Written with plain arithmetic so that it runs on numpy arrays and compiles with numba.

    Parameters
    ----------
    kind : int
        One of CONST, LIN, D2LIN, ABSLIN, TANH.
    xv : float or ndarray
        The state component the term reads [rad or rad/s].
    d2 : float or ndarray
        delta^2 = alpha^2 + beta^2 [rad^2].
    width : float
        Width of the smooth sign (TANH only) [unit of xv].

    Returns
    -------
    g, dg_dxv, dg_dd2
    """
    if kind == CONST:
        return 1.0 + 0.0 * xv, 0.0 * xv, 0.0 * xv
    if kind == LIN:
        return xv, 1.0 + 0.0 * xv, 0.0 * xv
    if kind == D2LIN:
        return d2 * xv, d2, xv
    if kind == ABSLIN:
        a = np.abs(xv)
        return xv * a, 2.0 * a, 0.0 * xv
    th = np.tanh(xv / width)
    return th, (1.0 - th * th) / width, 0.0 * xv


@dataclass(frozen=True)
class Term:
    """One additive term of alpha'' (axis 0) or beta'' (axis 1)."""

    parameter: str
    axis: int
    kind: int
    variable: int
    sign: float = 1.0
    dynamic_pressure: bool = False


# How a shared parameter carries over between tunnel conditions (docs/fitting.md, "Campaigns
# across tunnel conditions"): the rig factor its value is proportional to at a fixed physical
# quantity. "pitch_damping" is Q S d^2 / (2 u Iy) (a damping coefficient is what is shared),
# "pitch_stiffness" Q S d / Iy (a moment coefficient), "pitch_inertia" 1 / Iy (a torque), the
# yaw ones likewise with Iz; "none": the value itself is shared (a rate, an angle, a frequency).
SCALINGS = (
    "pitch_damping",
    "pitch_stiffness",
    "pitch_inertia",
    "yaw_damping",
    "yaw_stiffness",
    "yaw_inertia",
    "none",
)


@dataclass(frozen=True)
class Parameter:
    """A model parameter with its unit and how it carries over between tunnel conditions.

    ``scaling`` is one of :data:`SCALINGS`; ``trend`` marks a parameter that acts in
    proportion to a record's relative dynamic pressure, ``Q / Q_ref - 1`` (the
    ``*_varies_with_q`` effects of :data:`TRENDS`).
    """

    name: str
    unit: str
    description: str
    scaling: str = "none"
    trend: bool = False


@dataclass(frozen=True)
class Effect:
    """A named physical effect: parameters and the terms they enter.

    ``kind`` is "dynamic" (terms added to the accelerations), "drift" (the dynamic-pressure
    factor ``1 + r t`` on the baseline aerodynamic terms), "forcing" (a sinusoid of fitted
    amplitude, frequency and phase added to one axis's acceleration; ``axis`` says which)
    or "output" (a change of the recorded angles).
    """

    name: str
    parameters: tuple
    terms: tuple = ()
    kind: str = "dynamic"
    description: str = ""
    axis: int | None = None


def _K(i, unit, description, scaling):
    return Parameter(f"K{i}", unit, description, scaling)


BASELINE = Effect(
    name="baseline",
    parameters=(
        _K(1, "1/s", "pitch damping, (Q S d^2 / 2 u Iy) Cmq0", "pitch_damping"),
        _K(2, "1/(s rad^2)", "pitch damping, delta^2 term", "pitch_damping"),
        _K(3, "1/s^2", "pitch stiffness, (Q S d / Iy) Cma0", "pitch_stiffness"),
        _K(4, "1/(s^2 rad^2)", "pitch stiffness, delta^2 term", "pitch_stiffness"),
        # a control deflection's moment is aerodynamic: Q S d Cm_de de / Iy
        _K(5, "rad/s^2", "pitch trim, M_de de / Iy", "pitch_stiffness"),
        _K(6, "1/s", "yaw damping, (Q S d^2 / 2 u Iz) Cnr0", "yaw_damping"),
        _K(7, "1/(s rad^2)", "yaw damping, delta^2 term", "yaw_damping"),
        _K(8, "1/s^2", "yaw stiffness, -(Q S d / Iz) Cnb0", "yaw_stiffness"),
        _K(9, "1/(s^2 rad^2)", "yaw stiffness, delta^2 term", "yaw_stiffness"),
        _K(10, "rad/s^2", "yaw trim, N_dr dr / Iz", "yaw_stiffness"),
    ),
    terms=(
        Term("K1", 0, LIN, ALPHA_DOT, dynamic_pressure=True),
        Term("K2", 0, D2LIN, ALPHA_DOT, dynamic_pressure=True),
        Term("K3", 0, LIN, ALPHA, dynamic_pressure=True),
        Term("K4", 0, D2LIN, ALPHA, dynamic_pressure=True),
        Term("K5", 0, CONST, ALPHA),
        Term("K6", 1, LIN, BETA_DOT, dynamic_pressure=True),
        Term("K7", 1, D2LIN, BETA_DOT, dynamic_pressure=True),
        Term("K8", 1, LIN, BETA, dynamic_pressure=True),
        Term("K9", 1, D2LIN, BETA, dynamic_pressure=True),
        Term("K10", 1, CONST, BETA),
    ),
    description="the Note's equations of motion (Eqs. 6-7)",
)


def _axis_effects(stem, description, unit, symbol, kind, variable, sign, axis_rate, scaling):
    """The _pitch and _yaw variants of a single-parameter effect on one axis."""
    out = []
    for axis, suffix in ((0, "pitch"), (1, "yaw")):
        name = f"{stem}_{suffix}"
        var = variable + 2 * axis if axis_rate else variable
        out.append(
            Effect(
                name=name,
                parameters=(
                    Parameter(f"{name}.{symbol}", unit, description, f"{suffix}_{scaling}"),
                ),  # fmt: skip
                terms=(Term(f"{name}.{symbol}", axis, kind, var, sign),),
                description=f"{description} ({suffix})",
            )
        )
    return out


EFFECTS = {
    e.name: e
    for e in (
        *_axis_effects(
            "coulomb_friction",
            "dry bearing friction",
            "rad/s^2",
            "F",
            TANH,
            ALPHA_DOT,
            -1.0,
            True,
            "inertia",
        ),
        *_axis_effects(
            "quadratic_damping",
            "velocity-squared damping of the rig",
            "1/rad",
            "c",
            ABSLIN,
            ALPHA_DOT,
            -1.0,
            True,
            "inertia",
        ),
        *_axis_effects(
            "asymmetric_stiffness",
            "restoring moment not odd in angle",
            "1/(s^2 rad)",
            "a",
            ABSLIN,
            ALPHA,
            1.0,
            True,
            "stiffness",
        ),
        Effect(
            "cross_coupling_pitch_from_yaw",
            (
                Parameter(
                    "cross_coupling_pitch_from_yaw.k_beta",
                    "1/s^2",
                    "alpha'' per beta",
                    "pitch_stiffness",
                ),
                Parameter(
                    "cross_coupling_pitch_from_yaw.k_r",
                    "1/s",
                    "alpha'' per beta_dot",
                    "pitch_damping",
                ),
            ),
            (
                Term("cross_coupling_pitch_from_yaw.k_beta", 0, LIN, BETA),
                Term("cross_coupling_pitch_from_yaw.k_r", 0, LIN, BETA_DOT),
            ),
            description="aerodynamic cross-coupling into pitch",
        ),
        Effect(
            "cross_coupling_yaw_from_pitch",
            (
                Parameter(
                    "cross_coupling_yaw_from_pitch.k_alpha",
                    "1/s^2",
                    "beta'' per alpha",
                    "yaw_stiffness",
                ),
                Parameter(
                    "cross_coupling_yaw_from_pitch.k_q",
                    "1/s",
                    "beta'' per alpha_dot",
                    "yaw_damping",
                ),
            ),
            (
                Term("cross_coupling_yaw_from_pitch.k_alpha", 1, LIN, ALPHA),
                Term("cross_coupling_yaw_from_pitch.k_q", 1, LIN, ALPHA_DOT),
            ),
            description="aerodynamic cross-coupling into yaw",
        ),
        Effect(
            "dynamic_pressure_drift",
            (Parameter("dynamic_pressure_drift.r", "1/s", "relative drift rate of Q"),),
            kind="drift",
            description="tunnel dynamic pressure drifting during the run",
        ),
        *(
            Effect(
                f"periodic_forcing_{suffix}",
                (
                    Parameter(
                        f"periodic_forcing_{suffix}.A",
                        "rad/s^2",
                        "forcing amplitude",
                        f"{suffix}_inertia",
                    ),
                    Parameter(f"periodic_forcing_{suffix}.f", "Hz", "forcing frequency"),
                    Parameter(f"periodic_forcing_{suffix}.phi", "rad", "phase at the start"),
                ),
                kind="forcing",
                description=f"a fixed-frequency disturbance ({suffix}): buffet, shedding, "
                "tunnel or sting resonance",
                axis=axis,
            )
            for axis, suffix in ((0, "pitch"), (1, "yaw"))
        ),
        Effect(
            "axis_misalignment",
            (Parameter("axis_misalignment.phi", "rad", "camera/mirror roll about the view"),),
            kind="output",
            description="measured (alpha, beta) rotated by phi",
        ),
    )
}


def _trend(stem, coefficient, k, axis, variable, scaling):
    """A campaign effect: coefficient ``coefficient`` linear in the dynamic pressure.

    Its parameter ``b`` [unit of ``k`` at the reference rig] enters like ``k`` times
    ``x = Q / Q_ref - 1``: a record flown at Q has ``k = scale(Q) * (C + (b / scale_ref) x)``,
    so ``b / scale_ref`` is the coefficient's change per relative change of Q and
    ``b / (scale_ref Q_ref)`` its slope dC/dQ.
    """
    name = f"{stem}_varies_with_q"
    unit = "1/s" if variable in (ALPHA_DOT, BETA_DOT) else "1/s^2"
    text = f"{k} per relative change of Q, Q / Q_ref - 1 (the trend of {coefficient})"
    return Effect(
        name=name,
        parameters=(Parameter(f"{name}.b", unit, text, scaling, trend=True),),
        terms=(Term(f"{name}.b", axis, LIN, variable, dynamic_pressure=True),),
        description=f"{coefficient} changing linearly with the dynamic pressure "
        "(records at two or more tunnel conditions)",
    )


#: Campaign effects: a coefficient that changes with the tunnel condition. They need records
#: at two or more dynamic pressures (in one tunnel condition they are the coefficient itself).
TRENDS = {
    e.name: e
    for e in (
        _trend("cmq", "Cmq0", "K1", 0, ALPHA_DOT, "pitch_damping"),
        _trend("cma", "Cma0", "K3", 0, ALPHA, "pitch_stiffness"),
        _trend("cnr", "Cnr0", "K6", 1, BETA_DOT, "yaw_damping"),
        _trend("cnb", "Cnb0", "K8", 1, BETA, "yaw_stiffness"),
    )
}

#: The K each trend parameter adds to at a record's condition.
TREND_K = {
    p.name: next(
        b.parameter
        for b in BASELINE.terms
        if b.axis == t.axis and b.kind == t.kind and b.variable == t.variable
    )  # fmt: skip
    for e in TRENDS.values()
    for p, t in zip(e.parameters, e.terms, strict=True)
}


def effect(name):
    """Look up a named effect of the vocabulary; InputError names the choices."""
    from fitting._errors import InputError

    found = EFFECTS.get(name) or TRENDS.get(name)
    if found is None:
        raise InputError(
            f"unknown effect {name!r}; choose from {', '.join(sorted(EFFECTS) + list(TRENDS))}"
        )
    return found
