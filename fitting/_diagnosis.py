"""The outcome of :func:`fitting.diagnose`: the typed Diagnosis and its two faces.

``Diagnosis.to_dict`` is the diagnosis.json contract (docs/contracts.md) and
``Diagnosis.report`` the readable verdict, candidate table and gain.
"""

from dataclasses import dataclass, field

import numpy as np

from fitting._result import json_safe

SCHEMA = "stabfit.diagnosis/1"


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """Outcome of :func:`fitting.diagnose`.

    Attributes
    ----------
    judged : bool
        False when the records cannot support a verdict (too short, baseline failed).
    summary : str
        The verdict as one plain sentence (or a few).
    effects : tuple of str
        Effects named (empty when the baseline explains the data).
    baseline, extended : FitResult
    residual_tests : dict
        Whiteness, spectrum, cross-correlation and decay-envelope tests of the baseline.
    candidates : list of dict
        Every candidate of every round, with its score.
    gain : dict
    shifts : dict
        Coefficient -> change when the effects were modelled, absolute and in sigmas.
    remaining : dict
        Whiteness of the extended fit's residuals and, when they are not white, what the
        structure is (frequency, axis, amplitude, motion-locked or external).
    readings : dict
        Physical readings of the named effects' parameters, with each effect's size against
        the detection threshold of these records.
    axes : dict
        Per axis (alpha, beta): measured, judged, and why not.
    outliers : int
        Samples set aside as outliers before the search.
    seconds : float
    """

    judged: bool
    summary: str
    effects: tuple
    baseline: object
    extended: object
    residual_tests: dict = field(default_factory=dict)
    candidates: list = field(default_factory=list)
    gain: dict = field(default_factory=dict)
    shifts: dict = field(default_factory=dict)
    remaining: dict = field(default_factory=dict)
    readings: dict = field(default_factory=dict)
    axes: dict = field(default_factory=dict)
    outliers: int = 0
    seconds: float = 0.0

    def to_dict(self):
        """The diagnosis.json contract (docs/contracts.md), JSON-safe."""
        base = self.baseline.to_dict() if self.baseline is not None else {}
        base["residual_tests"] = self.residual_tests
        return json_safe(
            {
                "schema": SCHEMA,
                "judged": self.judged,
                "seconds": self.seconds,
                "axes": self.axes,
                "outliers": self.outliers,
                "baseline": base,
                "candidates": self.candidates,
                "verdict": {"effects": list(self.effects), "summary": self.summary},
                "gain": self.gain,
                "coefficient_shifts": self.shifts,
                "readings": self.readings,
                "extended_fit": self.extended.to_dict() if self.extended is not None else None,
                "remaining_structure": self.remaining,
            }
        )

    def report(self):
        """A readable summary: verdict, candidate table, gain."""
        lines = [self.summary]
        if not self.judged:
            return "\n".join(lines)
        lines.append("")
        lines.append(f"{'round':<6}{'candidate':<34}{'LR/k':>10}{'p (corr.)':>12}{'dBIC':>10}")
        for c in self.candidates:
            if c.get("screened_out"):
                lr, p, dbic = f"({c['score']:.1f})", "screened", ""
            elif not c["converged"]:
                lr, p, dbic = "failed", "", ""
            else:
                lr = f"{c['lr_colour_corrected']:.1f}"
                p, dbic = f"{c['p_corrected']:.2g}", f"{c['delta_bic']:.1f}"
            mark = " *" if c["selected"] else ""
            lines.append(f"{c['round']:<6}{c['effect']:<34}{lr:>10}{p:>12}{dbic:>10}{mark}")
        if self.effects:
            g = self.gain
            lines.append("")
            lines.append(
                f"SRSQ {g['srsq_baseline']:.4g} -> {g['srsq_extended']:.4g} rad^2 "
                f"({g['srsq_reduction_pct']:.1f} % less), delta BIC {g['delta_bic']:.1f}"
            )
            if g.get("holdout_rms_baseline_rad") is not None:
                lines.append(
                    f"hold-out RMS {np.degrees(g['holdout_rms_baseline_rad']):.5f} -> "
                    f"{np.degrees(g['holdout_rms_extended_rad']):.5f} deg"
                )
            for name, r in self.readings.items():
                value = f"{r['value']:.4g} ± {r['std']:.2g} {r['unit']}"
                times = r.get("times_threshold")
                above = f" ({times:.0f}x the detection threshold)" if times else ""
                lines.append(f"{name}: {r['label']} = {value}{above}")
            # moved: beyond 2 sigma and by more than 1 % (a 50-sigma shift of 0.03 % is not news)
            moved = [
                f"{c} {s['sigmas']:+.1f}σ ({s['relative_pct']:+.1f} %)"
                for c, s in self.shifts.items()
                if abs(s["sigmas"]) >= 2 and abs(s.get("relative_pct") or 0.0) >= 1.0
            ]
            if moved:
                lines.append("baseline coefficients that moved: " + ", ".join(moved))
        return "\n".join(lines)
