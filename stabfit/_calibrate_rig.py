"""``stabfit calibrate rig``: camera pose, zero angles and mark geometry from wind-off frames.

Found by ``stabfit/_cmd_calibrate.py`` (modules ``stabfit/_calibrate_*.py`` add sub-commands
of ``calibrate``); the work is done by :func:`tracking.calibrate_rig`.
"""

import logging
from pathlib import Path

logger = logging.getLogger(__name__)

_HELP = """\
Calibrate the rig geometry from wind-off frames of the model held at known (alpha, beta):
the virtual camera's pose from the tunnel fiducials (solvePnP through the mirror), the zero
readings, and a bundle adjustment of the camera pose, pivot, zeros and model-mark positions
over all the frames. Writes the rig file with its geometry tables replaced (every other table
unchanged) and a JSON residual report beside it. For synth calibration footage:
--frames DIR/wind_off (its truth.csv is the default --angles)."""


def register(sub):
    """Add ``rig`` to the ``calibrate`` sub-commands."""
    p = sub.add_parser(
        "rig",
        help="camera pose, zero angles and mark geometry from known-angle frames",
        description=_HELP,
    )
    p.add_argument("--rig", metavar="R", help="prior rig.toml (intrinsics, rough pose, marks)")
    p.add_argument(
        "--frames", metavar="SOURCE", help="wind-off frames: a folder, synth footage or film"
    )
    p.add_argument(
        "--angles",
        metavar="KNOWN.csv",
        help="known angles: frame, alpha_rad|alpha_deg, beta_rad|beta_deg (default: "
        "SOURCE/truth.csv when it exists); only the frames listed are used",
    )
    p.add_argument(
        "--camera", metavar="CAMERA.toml", help="intrinsics from `stabfit calibrate camera`"
    )
    p.add_argument(
        "--mark-sigma",
        metavar="L",
        help="prior sd of each mark coordinate about its rig position [length] (mark radius)",
    )
    p.add_argument("--out", metavar="RIG.toml", help="calibrated rig file")
    p.add_argument(
        "--report", metavar="REPORT.json", help="residual report (default: OUT.report.json)"
    )
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(handler=run_rig)


def run_rig(args):
    """Handler of ``stabfit calibrate rig``; returns the exit code."""
    from stabfit._checks import check_rig_file
    from stabfit_common import resolved_path, writing
    from tracking import InputError

    for option, value in (("--rig", args.rig), ("--frames", args.frames), ("--out", args.out)):
        if not value:
            raise InputError(f"{option}: required (see `stabfit calibrate rig --help`)")
    angles = args.angles
    if angles is None:
        default = Path(args.frames) / "truth.csv"
        if not default.is_file():
            raise InputError(f"--angles: give the known-angles CSV ({default} does not exist)")
        angles = default
    mark_sigma = None
    if args.mark_sigma is not None:
        try:
            mark_sigma = float(args.mark_sigma)
        except ValueError:
            raise InputError(f"--mark-sigma {args.mark_sigma}: expected a number") from None
        if not mark_sigma > 0 or mark_sigma == float("inf"):
            raise InputError(f"--mark-sigma {args.mark_sigma}: expected a positive length")
    out = Path(args.out)
    report = Path(args.report) if args.report else out.with_name(out.stem + ".report.json")
    # resolved: out/x/../x/c.toml is out/x/c.toml (the lock would take it for a second writer)
    if resolved_path(report) == resolved_path(out):
        raise InputError(f"--report {report}: must differ from --out")
    check_rig_file(args.rig)
    inputs = [args.rig, args.frames, angles, args.camera]
    with writing([out, report], args.force, inputs):
        return _calibrate(args, out, report, angles, mark_sigma)


def _calibrate(args, out, report, angles, mark_sigma):
    from stabfit_common import escape_line, write_text_atomic
    from tracking import (
        InputError,
        calibrate_rig,
        load_geometry,
        load_known_angles,
        report_json,
        rig_toml_with_geometry,
    )

    prior = load_geometry(args.rig)
    text = Path(args.rig).read_text(encoding="utf-8")
    known = load_known_angles(angles)
    cal = calibrate_rig(args.frames, prior, known, camera=args.camera, mark_sigma=mark_sigma)
    if not cal.success:
        raise InputError(
            f"{args.frames}: the adjustment did not converge ({cal.message}); "
            "check the known angles against the frames"
        )
    # paths are user data: escaped, a newline in one cannot end the comment
    note = [
        escape_line(
            f"geometry from `stabfit calibrate rig`: {len(cal.frames)} known-angle frames of "
            f"{args.frames} ({angles}), prior {args.rig}"
            + (f", intrinsics from {args.camera}" if args.camera else "")
        ),
    ]
    rig_text = rig_toml_with_geometry(text, cal.geometry, note=note)
    write_text_atomic(report, report_json(cal), force=args.force)
    write_text_atomic(out, rig_text, force=args.force)
    print(cal.report())
    print(f"wrote {out} and {report}")
    return 0
