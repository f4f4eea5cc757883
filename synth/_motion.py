"""The recorded motion of the model: angles at the sample times and at any instant between.

A :class:`Motion` gives the *recorded* angles (what the footage shows: measurement-side
effects such as ``axis_misalignment`` included) at the sample times and, for motion blur, at
any instant in between. It comes from :func:`synth.simulate` (the equations of motion),
:func:`synth.load_motion` (a motion file) or :func:`motion_from_arrays` (given samples).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from synth._errors import InputError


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
