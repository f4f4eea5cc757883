"""``stabfit synth [--rig R] --out DIR [--scenario NAME | --motion M.csv] [--seed N] ...``."""

import sys

from stabfit._checks import InputError
from stabfit._help import LazyHelp, effect_names
from stabfit._kernels import announce


def register(sub):
    """Add the ``synth`` sub-command."""
    p = sub.add_parser(
        "synth",
        help="render mirror-view footage of a known motion",
        description="Simulate a named scenario (or read a motion file) and render it as "
        "mirror-view film with defects: DIR/frames/, truth.csv, rig.toml, meta.json.",
    )
    p.add_argument("--rig", metavar="R", help="rig.toml (default: the seed rig, docs/contracts.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (must not exist)")
    source = p.add_mutually_exclusive_group()
    source.add_argument(
        "--scenario",
        metavar="NAME",
        help=LazyHelp(
            lambda: (
                "seed-table1-sim (default), seed-experimental, null (no effect), still, or "
                f"an effect name: {effect_names()} (docs/contracts.md)"
            )
        ),
    )
    source.add_argument("--motion", metavar="M.csv", help="render this motion (t_s, alpha, beta)")
    source.add_argument(
        "--calibration",
        action="store_true",
        help="write calibration footage instead: chessboard and ChArUco views through the "
        "rig's camera with their poses, and wind-off frames at known angles",
    )
    p.add_argument("--views", type=int, default=20, help="board poses per board for --calibration")
    p.add_argument("--seed", type=int, default=0, help="seed of every random defect (default 0)")
    p.add_argument(
        "--defects",
        default=None,
        choices=("none", "default", "heavy"),
        help="film-defect preset (default: default; none for --calibration)",
    )
    p.add_argument(
        "--defect",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override one defect magnitude, e.g. grain=0.02 (repeatable; 0 = off)",
    )
    p.add_argument(
        "--effect",
        action="append",
        default=[],
        metavar="NAME[=VALUE]",
        help="add an effect to a simulated scenario, e.g. coulomb_friction_pitch=0.5 or "
        "cross_coupling_pitch_from_yaw.k_beta=3 (repeatable; no value = its default)",
    )
    p.add_argument(
        "--marks",
        default="rig",
        choices=("rig", "disc"),
        help="marks as the rig says (default), or every mark and fiducial a flat disc facing aft",
    )
    p.add_argument(
        "--psf",
        default=None,
        choices=("gaussian", "defocus"),
        help="optics' point-spread function for flat-disc marks (default gaussian)",
    )
    p.add_argument("--psf-sigma", type=float, default=None, metavar="PX", help="Gaussian PSF sd")
    p.add_argument("--psf-radius", type=float, default=None, metavar="PX", help="defocus disc")
    p.add_argument(
        "--surround",
        type=float,
        default=None,
        metavar="RATIO",
        help="surround disc radius in mark radii (default 2.2; 0 = marks painted on the model)",
    )
    p.add_argument("--duration", type=float, default=3.0, help="scenario length [s] (default 3)")
    p.add_argument("--format", default="png", choices=("png", "tiff"), help="frame files")
    p.add_argument("--bits", type=int, default=8, choices=(8, 16), help="bit depth (default 8)")
    p.add_argument("--force", action="store_true", help="replace an existing DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def _pairs(items, what):
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not name:
            raise InputError(f"--{what} {item!r}: expected NAME=VALUE")
        if not sep:
            out[name] = None
            continue
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"--{what} {item!r}: {value!r} is not a number") from None
    return out


def _effects(items):
    """--effect items -> {effect: {parameter: value} | None}."""
    effects = {}
    for name, value in _pairs(items, "effect").items():
        effect, dot, param = name.partition(".")
        if dot:
            spec = effects.get(effect) or {}
            if value is None:
                raise InputError(f"--effect {name}: a parameter needs a value, e.g. {name}=1.0")
            spec[param] = value
            effects[effect] = spec
        elif value is None:
            effects.setdefault(effect, None)
        else:
            effects[effect] = value
    return effects


def run(args):
    """Build the motion, render it to --out, print one summary line."""
    from stabfit._checks import check_rig_file
    from stabfit_common import check_input_file, writing

    if args.rig:
        check_rig_file(args.rig)
    if args.motion:
        check_input_file(args.motion, "motion file")
    with writing([args.out], args.force, [args.rig, args.motion], ["folder"]):
        return _synth(args)


def _synth(args):
    from stabfit._checks import check_synth_size
    from synth import defects_preset, load_motion, render, resolve_rig, scenario

    rig = resolve_rig(args.rig)
    if not args.calibration and not args.motion:
        check_synth_size(args.duration, rig.geometry.camera.frame_rate)
    if args.marks == "disc":
        from dataclasses import replace

        from tracking import with_disc_marks

        rig = replace(rig, geometry=with_disc_marks(rig.geometry))
    optics = {
        key: value
        for key, value in (
            ("psf", args.psf),
            ("psf_sigma", args.psf_sigma),
            ("psf_radius", args.psf_radius),
            ("surround_ratio", args.surround),
        )
        if value is not None
    }
    from synth import Appearance, check_appearance

    appearance = Appearance(**optics)
    check_appearance(rig.geometry, appearance)
    defects = defects_preset(args.defects or ("none" if args.calibration else "default"))
    overrides = _pairs(args.defect, "defect")
    for name, value in overrides.items():
        if value is None:
            raise InputError(f"--defect {name}: give a magnitude, e.g. {name}=0.02 (0 = off)")
    if overrides:
        defects = defects.replace(**overrides)
    effects = _effects(args.effect)
    # what both footage writers take: the rig, its film defects and their seed, --force
    footage = {"rig": rig, "defects": defects, "seed": args.seed, "force": args.force}
    if args.calibration:
        from synth import write_calibration_footage

        if effects:
            raise InputError("--effect applies to a simulated --scenario, not to --calibration")
        out = write_calibration_footage(args.out, n_views=args.views, **footage)
        print(f"stabfit synth: wrote calibration footage ({args.views} views per board) to {out}")
        return 0
    if args.motion:
        if effects:
            raise InputError("--effect applies to a simulated --scenario, not to --motion")
        motion = load_motion(args.motion)
    else:
        name = args.scenario or "seed-table1-sim"
        motion = scenario(
            name,
            rig=rig.physics,
            frame_rate=rig.geometry.camera.frame_rate,
            duration=args.duration,
            effects=effects or None,
        )
    announce("synth")
    bar = None
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(motion.t), unit="frame", desc="synth", file=sys.stderr, leave=False)

        def progress(done):
            bar.update(done - bar.n)

    try:
        summary = render(
            motion,
            args.out,
            appearance=appearance,
            image_format=args.format,
            bit_depth=args.bits,
            progress=progress,
            extra_meta={"command_line": {k: v for k, v in vars(args).items() if k != "handler"}},
            **footage,
        )
    finally:
        if bar is not None:
            bar.close()
    print(
        f"stabfit synth: wrote {summary.n_files} frames ({summary.n_slots} camera slots, "
        f"{summary.dropped} dropped, {summary.duplicated} duplicated) of {motion.source} "
        f"to {summary.out}"
    )
    return 0
