"""One candidate effect of the diagnosis: its start, its fit and its score.

A candidate is fitted warm-started from the current model (periodic forcing from a
periodogram seed of the residual), and scored by the likelihood-ratio statistic over the
coloured-residual variance factor of its own new parameters, Bonferroni-corrected over the
candidates searched (docs/diagnosis.md).
"""

import numpy as np
from scipy import ndimage, special

from fitting._estimate import fit
from fitting._residual_tests import modal_frequencies
from fitting._terms import EFFECTS as SINGLE_EFFECTS
from fitting._terms import TANH, regressor

# Iterations allowed a periodic-forcing candidate (a frequency that wanders off its seed is
# not converging to a disturbance, and costs many RK4 substeps per sample).
FORCING_MAX_ITERATIONS = 25
# Relative half-width of the bands around the modal frequencies and their harmonics where a
# periodic forcing is not sought.
LOCKED_BAND = 0.08
# Periodic forcing is sought up to this many times the faster mode's frequency, whatever the
# frame rate: the rig passes a disturbance there (f / f_mode)^2 = 3600 times weaker than at
# its mode (71 dB), and the band is about what a 250 frames/s film of the seed rig (modes
# ~2 Hz) sees. Searched up to the Nyquist frequency of a 50 000 frames/s film instead, a white
# residual's largest ordinate of 500 000 lay at kHz, and each candidate then stepped that
# forcing in thousands of substeps a second without converging (a diagnosis took 261 s).
FORCING_BAND_MODES = 60.0


def _channel_srsq(result):
    """Per-channel sum of squared residuals and measured-sample counts."""
    srsq, n = np.zeros(2), np.zeros(2)
    for res in result.residuals:
        ok = np.isfinite(res)
        srsq += np.sum(np.where(ok, res, 0.0) ** 2, axis=0)
        n += ok.sum(axis=0)
    return srsq, n


def _new_kappa(trial, added):
    """Coloured-residual variance factor of the new parameters of a candidate fit (>= 1)."""
    if trial.covariance is None or trial.white_covariance is None:
        return 1.0
    index = [i for i, n in enumerate(trial.names) if n in added and n not in trial.held]
    if not index:
        return 1.0
    corrected = trial.covariance[np.ix_(index, index)]
    white = trial.white_covariance[np.ix_(index, index)]
    try:
        ratio = float(np.trace(np.linalg.solve(white, corrected))) / len(index)
    except np.linalg.LinAlgError:
        return 1.0
    return max(1.0, ratio) if np.isfinite(ratio) else 1.0


def score_candidate(current, candidate, added, dof, search):
    """Likelihood-ratio statistic, its colour-corrected value, p-value and kappa."""
    s0, n = _channel_srsq(current)
    s1, _ = _channel_srsq(candidate)
    ok = n > 0
    lr = float(np.sum(n[ok] * np.log(np.maximum(s0[ok], 1e-300) / np.maximum(s1[ok], 1e-300))))
    kappa = _new_kappa(candidate, added)
    p = min(1.0, float(special.chdtrc(dof, max(lr / kappa, 0.0))) * search)
    return lr, lr / kappa, p, kappa


def candidate_signals(result):
    """Each candidate's regressors along the baseline's motion, per record and channel."""
    states = [
        result.model.simulate(t, result.record_values(r), x0, plan)[0]
        for r, (t, x0, plan) in enumerate(
            zip(result.times, result.initial_conditions, result.plans, strict=True)
        )
    ]
    signals = {}
    for name, effect in SINGLE_EFFECTS.items():
        if effect.kind != "dynamic":
            continue
        per_record = []
        for x in states:
            d2 = x[:, 0] ** 2 + x[:, 2] ** 2
            s = np.zeros((len(x), 2))
            for term in effect.terms:
                width = result.model.coulomb_width if term.kind == TANH else 1.0
                g, _, _ = regressor(term.kind, x[:, term.variable], d2, width)
                s[:, term.axis] += term.sign * g
            per_record.append(s)
        signals[name] = per_record
    return signals


def forcing_seed(current, axis):
    """A start for periodic forcing on ``axis`` from the current fit's residual.

    The frequency is the peak of the zero-padded periodogram of the axis's residual, up to
    FORCING_BAND_MODES times the faster mode and away from the modal frequencies and their
    second and third harmonics (within LOCKED_BAND of them a residual is what a missing
    dynamic term leaves, not a disturbance); the
    residual's sinusoid there is the forced response, so the forcing is that response times
    the axis's transfer denominator s^2 - K_damping s - K_stiffness at s = i 2 pi f.

    Returns
    -------
    seed : dict
        Start values of A [rad/s^2], f [Hz], phi [rad] (with the forcing's names).
    statistic : float
        The periodogram peak over the local noise level (a running median of the
        periodogram), as a chi-square(2) statistic.
    """
    prefix = f"periodic_forcing_{('pitch', 'yaw')[axis]}"
    values = dict(zip(current.names, current.values, strict=True))
    modal = modal_frequencies(current)
    k_damp, k_stiff = (values["K1"], values["K3"]) if axis == 0 else (values["K6"], values["K8"])
    best = None
    for t, res in zip(current.times, current.residuals, strict=True):
        v = res[:, axis]
        ok = np.isfinite(v)
        if ok.sum() < 20:
            continue
        tt, vv = t[ok] - t[0], v[ok]
        dt = float(np.median(np.diff(tt)))
        n_fft = 1 << int(np.ceil(np.log2(8 * len(vv))))
        grid = np.interp(t[0] + dt * np.arange(len(vv)), t[ok], vv)
        power = np.abs(np.fft.rfft(grid - grid.mean(), n_fft)) ** 2 / len(vv)
        freqs = np.fft.rfftfreq(n_fft, dt)
        # the noise level around each frequency: a running median over +-10 Fourier bins
        # (median of an exponential = ln 2 x its mean), so that coloured residual, from a
        # missing dynamic term or a tracker, does not pass for a line
        pad = n_fft // len(vv)
        floor = ndimage.median_filter(power, size=20 * pad + 1, mode="reflect") / np.log(2)
        statistic = 2.0 * power / np.maximum(floor, 1e-300)
        # below one cycle over the record a sinusoid is a trend, not a frequency; at the
        # modes and their first harmonics it is what a missing dynamic term leaves behind
        statistic[freqs < 1.0 / (tt[-1] - tt[0])] = 0.0
        for fm in modal.values():
            for multiple in (1, 2, 3) if np.isfinite(fm) else ():
                statistic[np.abs(freqs - multiple * fm) <= LOCKED_BAND * fm] = 0.0
        finite = [fm for fm in modal.values() if np.isfinite(fm)]
        if finite:
            statistic[freqs > FORCING_BAND_MODES * max(finite)] = 0.0
        i = int(np.argmax(statistic))
        f, statistic = float(freqs[i]), float(statistic[i])
        basis = np.column_stack([np.sin(2 * np.pi * f * tt), np.cos(2 * np.pi * f * tt)])
        (a_sin, a_cos), *_ = np.linalg.lstsq(basis, vv, rcond=None)
        if best is None or statistic > best[1]:
            response = complex(a_sin, a_cos)  # r sin(wt + p) = Re-part bookkeeping below
            s = 2j * np.pi * f
            forcing = response * (s * s - k_damp * s - k_stiff)
            best = (
                {
                    f"{prefix}.A": float(abs(forcing)),
                    f"{prefix}.f": f,
                    f"{prefix}.phi": float(np.angle(forcing)),
                },
                statistic,
            )
    return best if best is not None else ({}, 0.0)


def candidate_fit(records, rig, effects, current, seed=None):
    """Fit with one more effect, warm-started from the current fit.

    The new parameters start at ``seed`` when given (periodic forcing), otherwise at their
    equation-error estimates, and at zero when that start ends no better than without the
    effect (a nonconvex term can lead it astray).
    """
    if seed:
        return fit(records, rig, effects, initial=current, warm_start_new=seed,
                   max_iterations=FORCING_MAX_ITERATIONS)  # fmt: skip
    trial = fit(records, rig, effects, initial=current, warm_start_new="equation_error")
    if trial and trial.srsq < current.srsq:
        return trial
    retry = fit(records, rig, effects, initial=current)
    if not trial or (retry and retry.srsq < trial.srsq):
        return retry
    return trial
