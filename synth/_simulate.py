"""The Note's equations integrated with chosen effects.

Coulomb friction is integrated exactly, not smoothed: while an axis slips its friction is
``-F sign(rate)`` with the sign fixed until an event finds the rate's zero; there the axis
sticks (rate held at exactly zero) while the other accelerations on it stay within ``F``,
and breaks away, in the direction of the net force, when they exceed it.
"""

import math

import numpy as np
from scipy.integrate import solve_ivp

from synth._defaults import EFFECT_DEFAULTS, SEED_DURATION, SEED_RELEASE, TABLE1_SIMULATION
from synth._errors import InputError
from synth._motion import Motion

RTOL = 1e-11
ATOL = 1e-13
_MAX_SEGMENTS = 200000
_HOLD_MARGIN = 0.02  # s integrated past the last sample (sub-exposures reach past it)


def _registry():
    """Non-negative magnitudes, exact-friction effects (name -> axis), measurement-side ones.

    All three read from the effect registry.
    """
    import fitting
    from fitting.effects import TANH

    non_negative = {p.name for e in fitting.EFFECTS.values() for p in e.parameters
                    if p.non_negative}  # fmt: skip
    coulomb = {name: e.terms[0].axis for name, e in fitting.EFFECTS.items()
               if any(t.kind == TANH for t in e.terms)}  # fmt: skip
    measurement = {name for name, e in fitting.EFFECTS.items() if e.kind == "output"}
    return non_negative, coulomb, measurement


def _effect_parameters(effects):
    """Validate ``{effect: {param: value} | value}`` -> (names, {full param name: value})."""
    import fitting

    if effects is None:
        return (), {}
    if isinstance(effects, str | list | tuple):
        effects = {name: None for name in ([effects] if isinstance(effects, str) else effects)}
    names, values = [], {}
    non_negative, _, _ = _registry()
    for name, spec in effects.items():
        if name not in fitting.EFFECTS:
            raise InputError(
                f"unknown effect {name!r}; choose from {', '.join(sorted(fitting.EFFECTS))}"
            )
        params = [p.name for p in fitting.EFFECTS[name].parameters]
        if spec is None:
            spec = EFFECT_DEFAULTS[name]
        elif not isinstance(spec, dict):
            if len(params) != 1:
                raise InputError(
                    f"effect {name!r} has parameters {params}; give them as a dict, not one number"
                )
            spec = {params[0]: spec}
        for key, value in spec.items():
            full = key if key.startswith(f"{name}.") else f"{name}.{key}"
            if full not in params:
                raise InputError(f"effect {name!r}: unknown parameter {key!r}; it has {params}")
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"effect parameter {full}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise InputError(
                    f"effect parameter {full}: expected a finite number, got {value!r}"
                )
            if full in non_negative and value < 0:
                raise InputError(
                    f"effect parameter {full}: a magnitude must be >= 0, got {value!r}"
                )
            values[full] = float(value)
        names.append(name)
    return tuple(names), values


def _check_number(value, label, positive=False):
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise InputError(f"{label}: expected a number, got {value!r}")
    if not math.isfinite(value) or (positive and value <= 0):
        raise InputError(
            f"{label}: expected a {'positive ' if positive else ''}finite number, got {value!r}"
        )
    return float(value)


def sample_times(frame_rate, duration, caller, too_short):
    """The sample times of ``duration`` s filmed at ``frame_rate``, both checked.

    Returns (t, frame_rate, duration); ``caller`` names the values in a bad-number message
    and ``too_short`` (formatted with ``duration`` and ``frame_rate``) is the message when
    that makes fewer than 2 frames.
    """
    frame_rate = _check_number(frame_rate, f"{caller} frame_rate", positive=True)
    duration = _check_number(duration, f"{caller} duration", positive=True)
    n = int(round(duration * frame_rate))
    if n < 2:
        raise InputError(too_short.format(duration=duration, frame_rate=frame_rate))
    return np.arange(n) / frame_rate, frame_rate, duration


class _Coulomb:
    """Exact Coulomb friction on up to two axes: slip with a fixed sign, or stick."""

    def __init__(self, model, theta, friction):
        self.model, self.theta = model, theta
        self.friction = friction  # axis -> F [rad/s^2]

    def other(self, t, x):
        """Accelerations without friction, shape (2,)."""
        return self.model.accelerations(t, x, self.theta)

    def mode_at(self, t, x, axis, rate):
        """Mode of an axis whose rate is ``rate``: +1/-1 slip, 0 stick."""
        if rate != 0.0:
            return 1 if rate > 0 else -1
        a = self.other(t, x)[axis]
        F = self.friction[axis]
        return 0 if abs(a) <= F else (1 if a > 0 else -1)


def _integrate(model, theta, x0, t_end, friction, t_start=0.0):
    """Integrate from t_start to t_end with exact Coulomb friction; list of dense segments."""
    coulomb = _Coulomb(model, theta, friction)
    x = np.array(x0, dtype=float)
    t = t_start
    modes = {axis: coulomb.mode_at(t, x, axis, x[2 * axis + 1]) for axis in friction}
    segments = []
    stick_events = 0
    while t < t_end:
        if len(segments) > _MAX_SEGMENTS:
            raise InputError(
                f"simulation: more than {_MAX_SEGMENTS} friction stick/slip segments; "
                "reduce the Coulomb friction"
            )
        current = dict(modes)
        for axis, mode in current.items():
            if mode == 0:
                x[2 * axis + 1] = 0.0

        def rhs(tt, xx, current=current):
            a = coulomb.other(tt, xx)
            dx = np.array([xx[1], a[0], xx[3], a[1]])
            for axis, mode in current.items():
                if mode == 0:
                    dx[2 * axis] = 0.0
                    dx[2 * axis + 1] = 0.0
                else:
                    dx[2 * axis + 1] -= coulomb.friction[axis] * mode
            return dx

        events, owners = [], []
        for axis, mode in current.items():
            if mode == 0:

                def breakaway(tt, xx, axis=axis):
                    return abs(coulomb.other(tt, xx)[axis]) - coulomb.friction[axis]

                breakaway.terminal, breakaway.direction = True, 1
                events.append(breakaway)
            else:

                def rest(tt, xx, axis=axis):
                    return xx[2 * axis + 1]

                rest.terminal, rest.direction = True, -mode
                events.append(rest)
            owners.append(axis)
        sol = solve_ivp(
            rhs,
            (t, t_end),
            x,
            method="DOP853",
            rtol=RTOL,
            atol=ATOL,
            dense_output=True,
            events=events or None,
        )
        if not sol.success:
            raise InputError(f"simulation failed at t = {t:.6g} s: {sol.message}")
        segments.append((t, sol.t[-1], sol.sol, current))
        t_new = float(sol.t[-1])
        x = sol.y[:, -1].copy()
        if sol.status != 1:
            break
        fired = [i for i, te in enumerate(sol.t_events) if len(te)]
        for i in fired:
            axis = owners[i]
            if current[axis] == 0:
                a = coulomb.other(t_new, x)[axis]
                modes[axis] = 1 if a > 0 else -1
            else:
                x[2 * axis + 1] = 0.0
                modes[axis] = coulomb.mode_at(t_new, x, axis, 0.0)
                if modes[axis] == 0:
                    stick_events += 1
        t = t_new
    return segments, stick_events


def _segments_evaluator(segments, x0, t_start):
    starts = np.array([s[0] for s in segments])
    x0 = np.asarray(x0, dtype=float)
    held = x0[1] == 0.0 and x0[3] == 0.0

    def evaluate(tt):
        out = np.empty((len(tt), 4))
        index = np.clip(np.searchsorted(starts, tt, side="right") - 1, 0, len(segments) - 1)
        for k in np.unique(index):
            sel = index == k
            t0, t1, sol, modes = segments[k]
            ts = np.clip(tt[sel], t0, t1)
            y = sol(ts).T
            for axis, mode in modes.items():
                if mode == 0:
                    y[:, 2 * axis + 1] = 0.0
            out[sel] = y
        before = tt < t_start
        if np.any(before):
            # Before the release the model is held (from rest) or moving at its initial rate.
            dt = tt[before] - t_start
            out[before] = x0
            if not held:
                out[before, 0] += x0[1] * dt
                out[before, 2] += x0[3] * dt
        return out

    return evaluate


def _recorded(states, t, effects, values):
    """The recorded angles and rates of dynamic ``states`` (N, 4) at times t [s].

    The measurement-side effects in ``effects``: the rotation of the recorded axes, then
    the readout terms ``p t**power`` added to the recorded angles (their rates follow).
    """
    import fitting

    out = states.copy()
    for name in effects:
        effect = fitting.EFFECTS[name]
        if effect.rotation:
            phi = values.get(effect.parameters[0].name, 0.0)
            c, s = math.cos(phi), math.sin(phi)
            rotated = out.copy()
            for a, b in ((0, 2), (1, 3)):  # (alpha, beta), then their rates
                rotated[:, a] = c * out[:, a] - s * out[:, b]
                rotated[:, b] = s * out[:, a] + c * out[:, b]
            out = rotated
    for name in effects:
        for term in fitting.EFFECTS[name].readout:
            p = values.get(term.parameter, 0.0)
            out[:, 2 * term.axis] += p * t**term.power
            if term.power:
                out[:, 2 * term.axis + 1] += p * term.power * t ** (term.power - 1)
    return out


def simulate(
    coefficients=None,
    *,
    rig=None,
    K=None,
    trims=(0.0, 0.0),
    initial=SEED_RELEASE,
    frame_rate=250.0,
    duration=SEED_DURATION,
    effects=None,
    source="simulate",
):
    """Integrate the Note's equations of motion with optional effects.

    Parameters
    ----------
    coefficients : mapping, optional
        Aerodynamic coefficients ``Cma0 ... Cnr2`` (docs/contracts.md); missing ones are zero.
        Default: Table 1's simulation column.
    rig : fitting.Rig, optional
        Rig physics for the coefficient -> K conversion (default: the seed rig).
    K : mapping, optional
        ``K1 .. K10`` directly, instead of ``coefficients`` (then ``trims`` is unused).
    trims : (float, float)
        ``K5`` and ``K10`` [rad/s^2].
    initial : sequence of 4 floats
        ``[alpha, alpha_dot, beta, beta_dot]`` at t = 0 [rad, rad/s].
    frame_rate : float
        Sample rate [1/s]; samples at ``t = i / frame_rate``.
    duration : float
        Length of the record [s]: ``round(duration * frame_rate)`` samples.
    effects : mapping or iterable of str, optional
        Effect name -> ``{parameter: value}`` (or one number for a one-parameter effect, or
        None for its documented default, :data:`EFFECT_DEFAULTS`); names from the
        vocabulary of docs/contracts.md. Measurement-side effects (the ``output`` kind:
        ``axis_misalignment`` and readout terms) change the recorded angles, not the dynamics.
    source : str
        Label (the scenario name).

    Returns
    -------
    Motion
        Integrated by DOP853 (rtol 1e-11), with exact Coulomb stick-slip.
    """
    import fitting

    names, values = _effect_parameters(effects)
    if rig is None:
        rig = fitting.default_rig()
    if K is not None:
        if coefficients is not None:
            raise InputError("simulate: give coefficients or K, not both")
        missing = [k for k in fitting.K_NAMES if k not in K]
        if missing:
            raise InputError(f"simulate: K is missing {missing}")
        params = {k: _check_number(K[k], f"simulate K {k}") for k in fitting.K_NAMES}
    else:
        coefficients = dict(TABLE1_SIMULATION if coefficients is None else coefficients)
        try:
            params = fitting.coefficients_to_K(coefficients, rig, trims=trims)
        except fitting.InputError as exc:
            raise InputError(f"simulate: {exc}") from None
    if np.shape(initial) != (4,):
        raise InputError(
            f"simulate initial: expected [alpha, alpha_dot, beta, beta_dot], got {initial!r}"
        )
    x0 = np.array([_check_number(v, "simulate initial") for v in initial])
    t, frame_rate, duration = sample_times(
        frame_rate, duration, "simulate",
        "simulate: duration {duration} s at {frame_rate} frames/s is < 2 frames",
    )  # fmt: skip
    n = len(t)
    _, coulomb, measurement = _registry()
    friction = {
        axis: values[f"{name}.F"]
        for name, axis in coulomb.items()
        if name in names and values.get(f"{name}.F", 0.0) > 0
    }
    dynamic = [e for e in names if e not in coulomb and e not in measurement]
    model = fitting.build_model(dynamic)
    params.update(values)
    theta = model.vector(params, default=0.0)
    segments, sticks = _integrate(model, theta, x0, t[-1] + _HOLD_MARGIN, friction)
    dyn_eval = _segments_evaluator(segments, x0, 0.0)
    measured = [e for e in names if e in measurement]
    if measured:

        def evaluate(tt):
            tt = np.asarray(tt, dtype=float)
            return _recorded(dyn_eval(tt), tt, measured, values)

    else:
        evaluate = dyn_eval
    dynamic_states = dyn_eval(t)
    settings = {
        "kind": "simulation",
        "coefficients": None if K is not None else coefficients,
        "K": {k: float(params[k]) for k in fitting.K_NAMES},
        "trims": [float(trims[0]), float(trims[1])] if K is None else None,
        "effects": {
            name: {p: values[p] for p in values if p.startswith(f"{name}.")} for name in names
        },
        "initial": x0.tolist(),
        "frame_rate": frame_rate,
        "duration": duration,
        "n_samples": n,
        "integrator": f"scipy DOP853, rtol {RTOL:g}, atol {ATOL:g}, exact Coulomb stick-slip",
        "friction_segments": len(segments),
        "stick_phases": sticks,
        "rig": {
            "dynamic_pressure": rig.dynamic_pressure,
            "speed": rig.speed,
            "reference_length": rig.reference_length,
            "reference_area": rig.reference_area,
            "Iy": rig.Iy,
            "Iz": rig.Iz,
            "polynomial_angle": rig.polynomial_angle,
            "system": rig.system,
        },
    }
    return Motion(
        t=t,
        states=evaluate(t),
        source=source,
        settings=settings,
        dynamic_states=dynamic_states if measured else None,
        _evaluate=evaluate,
    )
