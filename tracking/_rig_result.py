"""The rig calibration's result, its report, and its outputs: rig.toml rewritten, JSON."""

import json
import math
import tomllib
from dataclasses import dataclass, field

import numpy as np

from stabfit_common import replace_toml_tables
from tracking._geometry import (
    GEOMETRY_HEADER,
    RigGeometry,
    geometry_to_toml,
    load_geometry,
)


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """Outcome of :func:`calibrate_rig`.

    Attributes
    ----------
    geometry : RigGeometry
        The calibrated geometry.
    prior : RigGeometry
        The geometry it started from (intrinsics replaced when a camera file was given).
    frames : ndarray of shape (N,) of int
        Frame numbers used.
    alpha, beta : ndarray of shape (N,) [rad]
        Their known incidences.
    frame_rms_px : ndarray of shape (N,) [px]
        RMS residual of the registered model marks of each frame, after.
    frame_rms_prior_px : ndarray of shape (N,) [px]
        The same through the prior geometry (camera pose from the fiducials).
    mark_rms_px : dict
        Mark name -> RMS residual over the frames, after [px].
    fiducial_rms_px : float
        RMS residual of the registered fiducials, after [px].
    pnp_rms_px : float
        Fiducial reprojection RMS of the solvePnP pose [px].
    angle_error_prior, angle_error : ndarray of shape (N, 2) [rad]
        Pose solved from each frame's marks minus the known (alpha, beta), with the prior
        and with the calibrated geometry (in-sample: these frames were fitted).
    parameters : dict
        Name -> {"prior", "value", "std"} for the camera pose, pivot, zeros and marks
        [rad, length], and the intrinsics ``fx`` ... ``k3`` [px, 1] when they were
        re-estimated.
    sigma_px : float
        Detection noise the residuals were scaled by (estimated from them) [px].
    n_outliers : int
        Detections standardised beyond 5 sigma after the fit (down-weighted by the loss).
    success : bool
    message : str
    cost : float
        Final value of the robust cost.
    rejected : tuple of (int, str)
        Frames of the known-angles file left out, with the reason.
    fiducials_left_out : tuple of (str, str)
        The rig's fiducials the camera pose was fitted without, with the reason: their rig
        positions go to the output unchecked (a mis-surveyed fiducial is one).
    """

    geometry: RigGeometry
    prior: RigGeometry
    frames: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    frame_rms_px: np.ndarray
    frame_rms_prior_px: np.ndarray
    mark_rms_px: dict
    fiducial_rms_px: float
    pnp_rms_px: float
    angle_error_prior: np.ndarray
    angle_error: np.ndarray
    parameters: dict
    sigma_px: float
    n_outliers: int
    success: bool
    message: str
    cost: float
    rejected: tuple = field(default=())
    fiducials_left_out: tuple = field(default=())

    def report(self):
        """A plain-text residual report."""
        d = 180.0 / math.pi

        def rms(x):
            x = x[np.isfinite(x)]
            return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")

        g, p = self.geometry, self.prior
        lines = [
            f"calibrate rig: {len(self.frames)} known-angle frames, "
            f"{'converged' if self.success else 'NOT converged'} ({self.message})",
            f"  camera pose from fiducials (solvePnP): rms {self.pnp_rms_px:.4f} px",
            f"  detection noise sigma {self.sigma_px:.4f} px; outliers (> 5 sigma) "
            f"{self.n_outliers}",
            f"  mark residual rms: prior {rms(self.frame_rms_prior_px):.4f} px -> "
            f"calibrated {rms(self.frame_rms_px):.4f} px; fiducials {self.fiducial_rms_px:.4f} px",
            f"  known-angle error rms [deg] (in-sample): prior alpha "
            f"{rms(self.angle_error_prior[:, 0]) * d:.5f} beta "
            f"{rms(self.angle_error_prior[:, 1]) * d:.5f} -> calibrated alpha "
            f"{rms(self.angle_error[:, 0]) * d:.5f} beta {rms(self.angle_error[:, 1]) * d:.5f}",
            f"  zero_alpha {g.zero_alpha * d:+.5f} deg (prior {p.zero_alpha * d:+.5f}, "
            f"std {self.parameters['zero_alpha']['std'] * d:.5f})",
            f"  zero_beta  {g.zero_beta * d:+.5f} deg (prior {p.zero_beta * d:+.5f}, "
            f"std {self.parameters['zero_beta']['std'] * d:.5f})",
            "  pivot " + _vec(g.pivot) + " (prior " + _vec(p.pivot) + ")",
            "  camera rvec " + _vec(g.camera.rvec) + " (prior " + _vec(p.camera.rvec) + ")",
            "  camera tvec " + _vec(g.camera.tvec) + " (prior " + _vec(p.camera.tvec) + ")",
            "  per mark: rms px, moved by [length] (std of each coordinate)",
        ]
        for mk, mp in zip(g.model_marks, p.model_marks, strict=True):
            stds = [self.parameters[f"{mk.name}[{k}]"]["std"] for k in range(3)]
            lines.append(
                f"    {mk.name:<20s} {self.mark_rms_px[mk.name]:.4f} px  moved "
                f"{np.linalg.norm(mk.position - mp.position):.3g}  (std "
                + ", ".join(f"{s:.2g}" for s in stds)
                + ")"
            )
        lines.append("  per frame: alpha, beta [deg], rms px prior -> calibrated")
        for i, fr in enumerate(self.frames):
            lines.append(
                f"    frame {int(fr):>6d} {self.alpha[i] * d:+8.3f} {self.beta[i] * d:+8.3f}  "
                f"{self.frame_rms_prior_px[i]:.4f} -> {self.frame_rms_px[i]:.4f}"
            )
        for fr, why in self.rejected:
            lines.append(f"    frame {fr}: left out ({why})")
        for name, why in self.fiducials_left_out:
            lines.append(f"  fiducial {name}: left out ({why}); its position is not checked")
        return "\n".join(lines)

    def to_dict(self):
        """JSON-safe summary (angles in rad, lengths in the rig's unit)."""
        return {
            "schema": "stabfit.calibrate_rig/1",
            "success": bool(self.success),
            "message": self.message,
            "cost": float(self.cost),
            "n_frames": len(self.frames),
            "sigma_px": float(self.sigma_px),
            "n_outliers": int(self.n_outliers),
            "pnp_rms_px": float(self.pnp_rms_px),
            "fiducial_rms_px": float(self.fiducial_rms_px),
            "mark_rms_px": {k: _num(v) for k, v in self.mark_rms_px.items()},
            "frames": [
                {
                    "frame": int(fr),
                    "alpha_rad": float(self.alpha[i]),
                    "beta_rad": float(self.beta[i]),
                    "rms_px": _num(self.frame_rms_px[i]),
                    "rms_prior_px": _num(self.frame_rms_prior_px[i]),
                    "angle_error_rad": [_num(v) for v in self.angle_error[i]],
                    "angle_error_prior_rad": [_num(v) for v in self.angle_error_prior[i]],
                }
                for i, fr in enumerate(self.frames)
            ],
            "rejected": [{"frame": int(fr), "reason": why} for fr, why in self.rejected],
            "fiducials_left_out": [
                {"name": name, "reason": why} for name, why in self.fiducials_left_out
            ],
            "parameters": {
                k: {kk: _num(vv) for kk, vv in v.items()} for k, v in self.parameters.items()
            },
            "geometry": self.geometry.to_dict(),
        }


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _vec(v):
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


_GEOMETRY_TABLES = ("camera", "gimbal", "marks")


def rig_toml_with_geometry(text, geometry, note=()):
    """A rig.toml's text with its geometry tables replaced and every other table kept.

    Parameters
    ----------
    text : str
        The original rig.toml.
    geometry : RigGeometry
        The new geometry (written by :func:`tracking.geometry_to_toml`).
    note : sequence of str
        Comment lines put before the geometry.

    Returns
    -------
    str
        The physics tables (and any others, such as synth's ``[shape]``) with the user's
        comments, the old ``[camera]`` (with ``[camera.calibration]``), ``[gimbal]`` and
        ``[[marks.*]]`` tables replaced by the new geometry.
    """
    out = replace_toml_tables(
        text,
        _GEOMETRY_TABLES,
        geometry_to_toml(geometry),
        drop_comments=("# " + GEOMETRY_HEADER,),
        note=note,
    )
    if load_geometry(tomllib.loads(out)) != geometry:
        raise RuntimeError("rig.toml rewrite does not read back to the calibrated geometry")
    return out


def report_json(calibration):
    """The JSON report of a calibration as text."""
    return json.dumps(calibration.to_dict(), indent=2) + "\n"
