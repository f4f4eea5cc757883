"""The model-term library: baseline terms (the Note's Eqs. 6-7) and named effects.

Every dynamic term adds ``sign * p * q(t) * g(x)`` to alpha'' or beta'', where ``p`` is one
parameter, ``g`` a regressor of the state ``x = [alpha, alpha_dot, beta, beta_dot]`` and
``q(t) = 1 + r t`` when the term scales with dynamic pressure and ``dynamic_pressure_drift``
is in the model (1 otherwise); in a fit, t counts from each record's first sample. The
regressor kinds and their derivatives are all the integrator needs, so an effect made of
existing kinds is one module of the registry (``fitting.effects``, where every named effect is
declared), and a new kind is one more branch of :func:`regressor`; neither touches the
integrator or the estimator. Measurement-side effects change the recorded angles instead
(``output`` effects: a rotation, or readout terms ``p t**power``).
"""

import numpy as np

from fitting.effects import (
    ABSLIN,
    ALPHA,
    ALPHA_DOT,
    BETA,
    BETA_DOT,
    CONST,
    D2LIN,
    EFFECTS,
    LIN,
    STATE_NAMES,
    TANH,
    Effect,
    Parameter,
    Reading,
    Term,
    damping,
    stiffness,
)

__all__ = ["ABSLIN", "ALPHA", "ALPHA_DOT", "BETA", "BETA_DOT", "CONST", "D2LIN", "EFFECTS",
           "LIN", "STATE_NAMES", "TANH", "BASELINE", "TRENDS", "TREND_K", "Effect",
           "Parameter", "Term", "effect", "regressor"]  # fmt: skip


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


def _trend(stem, coefficient, k, axis, variable, scaling, factor):
    """A campaign effect: coefficient ``coefficient`` linear in the dynamic pressure.

    Its parameter ``b`` [unit of ``k`` at the reference rig] enters like ``k`` times
    ``x = Q / Q_ref - 1``: a record flown at Q has ``k = scale(Q) * (C + (b / scale_ref) x)``,
    so ``b / scale_ref`` is the coefficient's change per relative change of Q and
    ``b / (scale_ref Q_ref)`` its slope dC/dQ, the reading (``factor(rig)`` is the
    coefficient per K of the axis, signed).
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
        readings={
            f"{name}.b": Reading(
                f"d{coefficient}/dQ",
                lambda rig: factor(rig) / rig.dynamic_pressure,
                "1/rad per {force}/{length}^2",
            )
        },
    )


#: Campaign effects: a coefficient that changes with the tunnel condition. They need records
#: at two or more dynamic pressures (in one tunnel condition they are the coefficient itself).
TRENDS = {
    e.name: e
    for e in (
        # the slope with Q at the reference rig (yaw stiffness: K8 carries minus Cnb0)
        _trend("cmq", "Cmq0", "K1", 0, ALPHA_DOT, "pitch_damping", lambda r: 1 / damping(r, 0)),
        _trend("cma", "Cma0", "K3", 0, ALPHA, "pitch_stiffness", lambda r: 1 / stiffness(r, 0)),
        _trend("cnr", "Cnr0", "K6", 1, BETA_DOT, "yaw_damping", lambda r: 1 / damping(r, 1)),
        _trend("cnb", "Cnb0", "K8", 1, BETA, "yaw_stiffness", lambda r: -1 / stiffness(r, 1)),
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
