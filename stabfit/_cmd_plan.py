"""``stabfit plan --rig R [--rig R2 ...] [--prior table1|FIT] [--out plan.json] [...]``.

Further options: ``--noise-deg S`` or ``--noise-from ANGLES``, ``--frame-rate FPS``,
``--film-seconds T``, ``--max-amplitude-deg A``, ``--target C,C``, ``--plot sigma.png``,
``--force``.
"""

import io
import json
import math
from pathlib import Path

from stabfit._checks import frame_rate
from stabfit_common import (
    check_input_file,
    resolved_path,
    write_bytes_atomic,
    write_text_atomic,
    writing,
)


def register(sub):
    """Add the ``plan`` sub-command."""
    p = sub.add_parser(
        "plan",
        help="predict the coefficients' bounds of candidate release schedules, before filming",
        description="Experiment design: for candidate schedules of releases (amplitude, number "
        "of releases, combined or single-axis, tunnel conditions) at one total film length, "
        "predict the Cramér-Rao 1σ of every coefficient from the exact sensitivities at prior "
        "coefficients (no simulation, no fit) and the detection threshold of every effect, "
        "and recommend the schedule that pins the target coefficients best (default the δ² "
        "damping terms Cmq2, Cnr2).",
    )
    p.add_argument(
        "--rig",
        required=True,
        action="append",
        metavar="R",
        help="rig.toml of a tunnel condition available; repeat for several (the coefficients "
        "refer to the first)",
    )
    p.add_argument(
        "--prior",
        default="table1",
        metavar="PRIOR",
        help="prior coefficients: 'table1' (the Note's simulation column, the default) or a "
        "fit.json",
    )
    noise = p.add_mutually_exclusive_group()
    noise.add_argument(
        "--noise-deg",
        type=float,
        default=None,
        metavar="S",
        help="measurement noise, 1σ on alpha and beta [deg] (default 0.03)",
    )
    noise.add_argument(
        "--noise-from",
        metavar="ANGLES",
        help="take the noise from a tracked film: the median of its sigma columns",
    )
    p.add_argument("--frame-rate", type=frame_rate, default=250.0, metavar="FPS",
                   help="camera frame rate [frames/s] (default 250)")  # fmt: skip
    p.add_argument("--film-seconds", type=float, default=3.0, metavar="T",
                   help="total film length every schedule shares [s] (default 3)")  # fmt: skip
    p.add_argument("--max-amplitude-deg", type=float, default=35.0, metavar="A",
                   help="largest safe release angle of the rig [deg] (default 35)")  # fmt: skip
    p.add_argument("--target", default="Cmq2,Cnr2", metavar="C,C",
                   help="coefficients whose relative σ the recommendation minimises")  # fmt: skip
    p.add_argument("--out", metavar="PLAN", help="write plan.json")
    p.add_argument("--plot", metavar="PNG", help="draw σ of the first target against amplitude")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(handler=run)


def _prior(spec, unit):
    """Prior coefficients from 'table1' or a fit.json (InputError naming the file and key).

    The ``*2`` coefficients are returned per ``unit`` (the plan rig's ``polynomial_angle``):
    Table 1's are per rad², a fit.json's per its own rig's ``polynomial_angle``.
    """
    from fitting import ANGLE_UNITS, COEFFICIENT_NAMES
    from stabfit._checks import InputError

    if spec == "table1":
        from synth import TABLE1_SIMULATION

        return _per_unit(dict(TABLE1_SIMULATION), "rad", unit)
    check_input_file(spec, "prior fit.json")
    try:
        data = json.loads(Path(spec).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{spec}: not a readable fit.json ({exc})") from None
    coefficients = data.get("coefficients") if isinstance(data, dict) else None
    if not isinstance(coefficients, dict) or not coefficients:
        raise InputError(f"{spec}: no 'coefficients' (a fit that converged writes them); use "
                         "--prior table1 or another fit.json")  # fmt: skip
    out = {}
    for name, entry in coefficients.items():
        value = entry.get("value") if isinstance(entry, dict) else None
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise InputError(f"{spec}: coefficients.{name}.value = {value!r} is not a number")
        out[name] = float(value)
    missing = [n for n in COEFFICIENT_NAMES if n not in out]
    if missing:
        # a coefficient left out would be planned as zero (an axis without damping)
        raise InputError(f"{spec}: no {', '.join('coefficients.' + n for n in missing)} (a "
                         f"fit.json has all of {', '.join(COEFFICIENT_NAMES)}); use a complete "
                         "fit.json or --prior table1")  # fmt: skip
    rig = data.get("rig")
    own = rig.get("polynomial_angle") if isinstance(rig, dict) else None
    if own is None and not any(out[n] for n in COEFFICIENT_NAMES if n.endswith("2")):
        own = unit  # no delta^2 term: the unit changes nothing
    if own is None:
        raise InputError(f"{spec}: no rig.polynomial_angle, the unit of δ in its *2 "
                         "coefficients (a fit.json records it); add 'rad' or 'deg'")  # fmt: skip
    if not isinstance(own, str) or own not in ANGLE_UNITS:
        raise InputError(f"{spec}: rig.polynomial_angle = {own!r}; expected 'rad' or 'deg'")
    return _per_unit(out, own, unit)


def _per_unit(coefficients, own, unit):
    """The ``*2`` coefficients, per ``own``², restated per ``unit``² (the plan rig's)."""
    from fitting import polynomial_scale

    factor = polynomial_scale(own) / polynomial_scale(unit)
    return {n: v * factor if n.endswith("2") else v for n, v in coefficients.items()}


def _noise(args):
    """Noise [rad]: --noise-deg, the median sigma of --noise-from, or 0.03 deg."""
    import numpy as np

    from stabfit._checks import InputError

    if args.noise_from:
        import fitting

        check_input_file(args.noise_from, "angles file")
        record = fitting.load_record(args.noise_from)
        if record.sigma is None:
            raise InputError(f"{args.noise_from}: no sigma_alpha/sigma_beta columns (a tracked "
                             "film's angles.csv has them); give --noise-deg instead")  # fmt: skip
        sigma = record.sigma[np.isfinite(record.measured) & record.measured_axes[None, :]]
        if not len(sigma):
            raise InputError(f"{args.noise_from}: no measured sample carries a sigma")
        return float(np.median(sigma))
    value = 0.03 if args.noise_deg is None else args.noise_deg
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"--noise-deg {value!r}: expected a positive noise level in degrees")
    return math.radians(value)


def run(args):
    """Predict, print the table and the recommendation; write plan.json and the plot."""
    from stabfit._checks import InputError, check_rig_file

    for path in dict.fromkeys(args.rig):
        check_rig_file(path)
    if args.plot and args.out and resolved_path(args.plot) == resolved_path(args.out):
        raise InputError(f"{args.plot}: --plot and --out must be different paths")
    for label, value in (("--film-seconds", args.film_seconds),
                         ("--max-amplitude-deg", args.max_amplitude_deg)):  # fmt: skip
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"{label} {value!r}: expected a positive number")
    if args.max_amplitude_deg >= 90:
        raise InputError(f"--max-amplitude-deg {args.max_amplitude_deg!r}: a gimbal release "
                         "starts below 90 deg")  # fmt: skip
    target = [t.strip() for t in args.target.split(",") if t.strip()]
    inputs = [*args.rig] + ([args.prior] if args.prior != "table1" else [])
    inputs += [args.noise_from] if args.noise_from else []
    with writing([args.out, args.plot], args.force, inputs):
        import fitting

        rigs = [fitting.load_rig(p) for p in args.rig]
        prior = _prior(args.prior, rigs[0].polynomial_angle)
        noise = _noise(args)
        result = fitting.plan(rigs, prior, noise=noise, frame_rate=args.frame_rate,
                              film_seconds=args.film_seconds,
                              max_amplitude=math.radians(args.max_amplitude_deg),
                              target=target)  # fmt: skip
        # both outputs are made before either is written: a failure writes nothing
        text = json.dumps(result.to_dict(), indent=2, allow_nan=False) + "\n"
        png = None
        if args.plot:
            ax = fitting.plot_plan(result)
            buf = io.BytesIO()
            ax.figure.savefig(buf, format="png", dpi=120, bbox_inches="tight")
            png = buf.getvalue()
        if args.out:
            write_text_atomic(args.out, text, args.force)
        if png is not None:
            write_bytes_atomic(args.plot, png, args.force)
    print(result.report())
    return 0
