"""Truth motions: the Note's equations integrated with chosen effects, or a motion file.

A :class:`Motion` gives the *recorded* angles (what the footage shows: measurement-side
effects such as ``axis_misalignment`` included) at the sample times and, for motion blur, at
any instant in between.

Coulomb friction is integrated exactly, not smoothed: while an axis slips its friction is
``-F sign(rate)`` with the sign fixed until an event finds the rate's zero; there the axis
sticks (rate held at exactly zero) while the other accelerations on it stay within ``F``,
and breaks away, in the direction of the net force, when they exceed it.
"""

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from synth._errors import InputError

logger = logging.getLogger(__name__)

RTOL = 1e-11
ATOL = 1e-13
_MAX_SEGMENTS = 200000
_HOLD_MARGIN = 0.02  # s integrated past the last sample (sub-exposures reach past it)

#: The Note's Table 1: the simulation inputs and the experimental fit.
TABLE1_SIMULATION = {
    "Cma0": -60.0,
    "Cma2": 0.1,
    "Cmq0": -1500.0,
    "Cmq2": -2.5,
    "Cnb0": 40.0,
    "Cnb2": 0.05,
    "Cnr0": -1500.0,
    "Cnr2": 7.0,
}
TABLE1_EXPERIMENTAL = {
    "Cma0": -57.2,
    "Cma2": 0.03,
    "Cmq0": -2120.0,
    "Cmq2": 3.1,
    "Cnb0": 33.2,
    "Cnb2": -0.01,
    "Cnr0": -1620.0,
    "Cnr2": 1.8,
}

#: Release used by the scenarios: alpha = beta = 28 deg (delta ~ 40 deg), from rest.
SEED_RELEASE = (math.radians(28.0), 0.0, math.radians(28.0), 0.0)
SEED_DURATION = 3.0

#: Default magnitude of each vocabulary effect in its scenario (see docs/synth.md).
EFFECT_DEFAULTS = {
    # 8x the diagnosis's detection threshold (docs/diagnosis.md); no stick within 3 s
    "coulomb_friction_pitch": {"coulomb_friction_pitch.F": 0.1},
    "coulomb_friction_yaw": {"coulomb_friction_yaw.F": 0.1},
    "quadratic_damping_pitch": {"quadratic_damping_pitch.c": 0.1},
    "quadratic_damping_yaw": {"quadratic_damping_yaw.c": 0.1},
    "cross_coupling_pitch_from_yaw": {
        "cross_coupling_pitch_from_yaw.k_beta": 5.0,
        "cross_coupling_pitch_from_yaw.k_r": 0.2,
    },
    "cross_coupling_yaw_from_pitch": {
        "cross_coupling_yaw_from_pitch.k_alpha": 5.0,
        "cross_coupling_yaw_from_pitch.k_q": 0.2,
    },
    "asymmetric_stiffness_pitch": {"asymmetric_stiffness_pitch.a": 30.0},
    "asymmetric_stiffness_yaw": {"asymmetric_stiffness_yaw.a": 30.0},
    "dynamic_pressure_drift": {"dynamic_pressure_drift.r": 0.02},
    "axis_misalignment": {"axis_misalignment.phi": 0.02},
    # a 9 Hz buffet: ~0.04 deg of response, well above 0.03 deg white noise over 3 s
    "periodic_forcing_pitch": {
        "periodic_forcing_pitch.A": 2.0,
        "periodic_forcing_pitch.f": 9.0,
        "periodic_forcing_pitch.phi": 0.0,
    },
    "periodic_forcing_yaw": {
        "periodic_forcing_yaw.A": 2.0,
        "periodic_forcing_yaw.f": 9.0,
        "periodic_forcing_yaw.phi": 0.0,
    },
}

# Parameters that are magnitudes of dissipation and must not be negative.
_NON_NEGATIVE = {
    "coulomb_friction_pitch.F",
    "coulomb_friction_yaw.F",
    "quadratic_damping_pitch.c",
    "quadratic_damping_yaw.c",
    "periodic_forcing_pitch.A",
    "periodic_forcing_pitch.f",
    "periodic_forcing_yaw.A",
    "periodic_forcing_yaw.f",
}
_COULOMB = {"coulomb_friction_pitch": 0, "coulomb_friction_yaw": 1}
_MEASUREMENT = {"axis_misalignment"}


@dataclass(frozen=True, eq=False)
class Motion:
    """A motion of the model, as recorded.

    Attributes
    ----------
    t : ndarray of shape (N,)
        Sample (frame mid-exposure) times [s].
    states : ndarray of shape (N, 4)
        Recorded ``[alpha, alpha_dot, beta, beta_dot]`` at ``t`` [rad, rad/s].
    source : str
        "simulate", a scenario name, or the motion file's path.
    settings : dict
        JSON-safe description of how the motion was made (for meta.json).
    dynamic_states : ndarray of shape (N, 4) or None
        The states of the equations of motion, when measurement-side effects make the
        recorded angles differ from them.
    """

    t: np.ndarray
    states: np.ndarray
    source: str
    settings: dict = field(default_factory=dict)
    dynamic_states: np.ndarray | None = None
    _evaluate: object = None

    @property
    def alpha(self):
        """Recorded alpha at ``t`` [rad]."""
        return self.states[:, 0]

    @property
    def beta(self):
        """Recorded beta at ``t`` [rad]."""
        return self.states[:, 2]

    @property
    def frame_rate(self):
        """Samples per second (from the mean spacing) [1/s]."""
        if len(self.t) < 2:
            return float("nan")
        # rounded to 12 digits: a rate from sample spacing carries rounding (250.00000000000003)
        return float(f"{(len(self.t) - 1) / (self.t[-1] - self.t[0]):.12g}")

    def evaluate(self, t):
        """Recorded states at any instants (sub-exposures).

        Parameters
        ----------
        t : array_like of shape (n,)
            Times [s]; a little before the first or after the last sample is allowed.

        Returns
        -------
        ndarray of shape (n, 4)
            ``[alpha, alpha_dot, beta, beta_dot]`` [rad, rad/s].
        """
        return self._evaluate(np.atleast_1d(np.asarray(t, dtype=float)))


# ---------------------------------------------------------------- motion files


def _read_motion_csv(path):
    from fitting import InputError as RecordError
    from fitting._records import read_csv_table

    path = Path(path)
    try:
        header, rows, line_numbers, _ = read_csv_table(path, "motion")
    except RecordError as exc:
        raise InputError(str(exc)) from None
    return path, header, rows, line_numbers


def _column(header, base, path, required, rate=False):
    units = ("rad_s", "deg_s") if rate else ("rad", "deg")
    found = [u for u in units if f"{base}_{u}" in header]
    if len(found) > 1:
        raise InputError(f"{path}: both {base}_{units[0]} and {base}_{units[1]} given; keep one")
    if not found:
        if required:
            raise InputError(
                f"{path}: missing column '{base}_{units[0]}' (or '{base}_{units[1]}'); "
                f"header is {header}"
            )
        return None
    return f"{base}_{found[0]}", found[0].startswith("deg")


def load_motion(path):
    """Read a motion file to render exactly.

    Columns: ``t_s``, ``alpha_rad`` (or ``alpha_deg``), ``beta_rad`` (or ``beta_deg``) and
    optionally ``alpha_dot_rad_s`` and ``beta_dot_rad_s`` (or ``_deg_s``). One frame is
    rendered per row, at exactly the row's angles (mid-exposure); between rows (the
    sub-exposures of motion blur) the motion is a cubic Hermite interpolant through the
    given rates, or a not-a-knot cubic spline when no rates are given.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    Motion

    Raises
    ------
    InputError
        Unreadable file, missing columns, an empty or non-numeric cell, time not strictly
        increasing, fewer than 2 rows.
    """
    path, header, rows, numbers = _read_motion_csv(path)
    if "t_s" not in header:
        raise InputError(f"{path}: missing column 't_s' (time in seconds); header is {header}")
    columns = {
        "t": ("t_s", False),
        "alpha": _column(header, "alpha", path, True),
        "beta": _column(header, "beta", path, True),
        "alpha_dot": _column(header, "alpha_dot", path, False, rate=True),
        "beta_dot": _column(header, "beta_dot", path, False, rate=True),
    }
    if (columns["alpha_dot"] is None) != (columns["beta_dot"] is None):
        raise InputError(f"{path}: give both rate columns (alpha_dot_*, beta_dot_*) or neither")
    if len(rows) < 2:
        raise InputError(f"{path}: {len(rows)} data rows; a motion needs at least 2")
    values = {}
    for key, spec in columns.items():
        if spec is None:
            continue
        name, degrees = spec
        index = header.index(name)
        out = np.empty(len(rows))
        for r, row in enumerate(rows):
            if len(row) != len(header):
                raise InputError(
                    f"{path}: line {numbers[r]} has {len(row)} cells, the header has {len(header)}"
                )
            cell = row[index].strip()
            try:
                out[r] = float(cell)
            except ValueError:
                what = "empty" if not cell else f"{cell!r} is not a number"
                raise InputError(
                    f"{path}: line {numbers[r]}, column '{name}': {what}; "
                    "a motion file needs every value"
                ) from None
            if not math.isfinite(out[r]):
                raise InputError(f"{path}: line {numbers[r]}, column '{name}': not finite")
        values[key] = np.radians(out) if degrees else out
    t = values["t"]
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise InputError(
            f"{path}: line {numbers[i]}: time {float(t[i])!r} s does not increase "
            f"(previous {float(t[i - 1])!r} s); times must be strictly increasing"
        )
    if np.ptp(steps) > 1e-6 * np.mean(steps):
        logger.warning("%s: sample times are not evenly spaced; frames are rendered at them", path)
    return motion_from_arrays(
        t,
        values["alpha"],
        values["beta"],
        values.get("alpha_dot"),
        values.get("beta_dot"),
        source=str(path),
    )


def motion_from_arrays(t, alpha, beta, alpha_dot=None, beta_dot=None, source="arrays"):
    """A :class:`Motion` that passes exactly through given samples.

    Parameters
    ----------
    t : array_like of shape (N,)
        Strictly increasing times [s].
    alpha, beta : array_like of shape (N,)
        Angles [rad].
    alpha_dot, beta_dot : array_like of shape (N,), optional
        Rates [rad/s]; without them the rates are those of a cubic spline.
    source : str
        Label.

    Returns
    -------
    Motion
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
        raise InputError(f"{source}: times must be a strictly increasing list of >= 2 numbers")
    alpha, beta = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    if alpha.shape != t.shape or beta.shape != t.shape:
        raise InputError(f"{source}: alpha and beta need one value per time")
    if alpha_dot is None or beta_dot is None:
        fa, fb = CubicSpline(t, alpha), CubicSpline(t, beta)
        alpha_dot, beta_dot = fa(t, 1), fb(t, 1)
        rates = "cubic spline"
    else:
        alpha_dot = np.asarray(alpha_dot, dtype=float)
        beta_dot = np.asarray(beta_dot, dtype=float)
        fa, fb = CubicHermiteSpline(t, alpha, alpha_dot), CubicHermiteSpline(t, beta, beta_dot)
        rates = "given"

    def evaluate(tt):
        return np.column_stack([fa(tt), fa(tt, 1), fb(tt), fb(tt, 1)])

    states = np.column_stack([alpha, alpha_dot, beta, beta_dot])
    return Motion(
        t=t,
        states=states,
        source=source,
        settings={"kind": "motion file", "path": source, "rates": rates, "n_samples": len(t)},
        _evaluate=evaluate,
    )


# ---------------------------------------------------------------- simulation


def _effect_parameters(effects):
    """Validate ``{effect: {param: value} | value}`` -> (names, {full param name: value})."""
    import fitting

    if effects is None:
        return (), {}
    if isinstance(effects, str | list | tuple):
        effects = {name: None for name in ([effects] if isinstance(effects, str) else effects)}
    names, values = [], {}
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
            if full in _NON_NEGATIVE and value < 0:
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


def _misaligned(states, phi):
    c, s = math.cos(phi), math.sin(phi)
    out = states.copy()
    out[:, 0] = c * states[:, 0] - s * states[:, 2]
    out[:, 2] = s * states[:, 0] + c * states[:, 2]
    out[:, 1] = c * states[:, 1] - s * states[:, 3]
    out[:, 3] = s * states[:, 1] + c * states[:, 3]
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
        vocabulary of docs/contracts.md. ``axis_misalignment`` rotates the recorded
        angles, not the dynamics.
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
    frame_rate = _check_number(frame_rate, "simulate frame_rate", positive=True)
    duration = _check_number(duration, "simulate duration", positive=True)
    n = int(round(duration * frame_rate))
    if n < 2:
        raise InputError(f"simulate: duration {duration} s at {frame_rate} frames/s is < 2 frames")
    t = np.arange(n) / frame_rate
    friction = {
        axis: values[f"{name}.F"]
        for name, axis in _COULOMB.items()
        if name in names and values.get(f"{name}.F", 0.0) > 0
    }
    dynamic = [e for e in names if e not in _COULOMB and e not in _MEASUREMENT]
    model = fitting.build_model(dynamic)
    params.update(values)
    theta = model.vector(params, default=0.0)
    segments, sticks = _integrate(model, theta, x0, t[-1] + _HOLD_MARGIN, friction)
    dyn_eval = _segments_evaluator(segments, x0, 0.0)
    phi = values.get("axis_misalignment.phi", 0.0) if "axis_misalignment" in names else 0.0
    if phi:

        def evaluate(tt):
            return _misaligned(dyn_eval(tt), phi)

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
        dynamic_states=dynamic_states if phi else None,
        _evaluate=evaluate,
    )


# ---------------------------------------------------------------- scenarios


def scenario_names():
    """Names accepted by :func:`scenario`."""
    import fitting

    return ("seed-table1-sim", "seed-experimental", "null", "still", *sorted(fitting.EFFECTS))


def scenario(name, rig=None, frame_rate=250.0, duration=SEED_DURATION, effects=None):
    """A named truth motion (docs/synth.md).

    Parameters
    ----------
    name : str
        "seed-table1-sim" (Table 1's simulation inputs, released from alpha = beta = 28 deg
        at rest), "seed-experimental" (Table 1's experimental fit, same release), "null"
        (the null hypothesis of the effect scenarios: the seed-table1-sim motion with no
        effect, under its own name), "still" (the model held at zero incidence: the noise
        floor), or an effect name of the vocabulary in docs/contracts.md (seed-table1-sim
        plus that effect at its :data:`EFFECT_DEFAULTS` magnitude).
    rig : fitting.Rig, optional
        Rig physics (default: the seed rig).
    frame_rate : float
        [frames/s]
    duration : float
        [s]
    effects : mapping, optional
        More effects for a simulated scenario (as for :func:`simulate`); they override the
        scenario's own magnitudes.

    Returns
    -------
    Motion
    """
    import fitting

    def run(coefficients, own):
        merged = dict(own)
        for key, value in (effects or {}).items():
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
        return simulate(
            coefficients,
            rig=rig,
            frame_rate=frame_rate,
            duration=duration,
            effects=merged or None,
            source=name,
        )

    if name in ("seed-table1-sim", "null"):
        return run(TABLE1_SIMULATION, {})
    if name == "seed-experimental":
        return run(TABLE1_EXPERIMENTAL, {})
    if name == "still":
        if effects:
            raise InputError("scenario still holds the model still; effects do not apply to it")
        frame_rate = _check_number(frame_rate, "scenario frame_rate", positive=True)
        duration = _check_number(duration, "scenario duration", positive=True)
        n = int(round(duration * frame_rate))
        if n < 2:
            raise InputError(f"scenario still: duration {duration} s gives fewer than 2 frames")
        t = np.arange(n) / frame_rate
        zero = np.zeros(n)
        motion = motion_from_arrays(t, zero, zero, zero, zero, name)
        return Motion(
            t=motion.t,
            states=motion.states,
            source=name,
            settings={
                "kind": "still",
                "frame_rate": frame_rate,
                "duration": duration,
                "n_samples": n,
            },
            _evaluate=motion._evaluate,
        )
    if name in fitting.EFFECTS:
        return run(TABLE1_SIMULATION, {name: dict(EFFECT_DEFAULTS[name])})
    raise InputError(f"unknown scenario {name!r}; choose from {', '.join(scenario_names())}")
