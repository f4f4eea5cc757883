"""``stabfit fit ANGLES... --rig R [--rig R2 ...] --out fit.json [--effects a,b] [--force]``."""

import json
import os
import sys
from contextlib import nullcontext

from stabfit._help import LazyHelp, effect_names
from stabfit._inputs import load_records
from stabfit._kernels import announce
from stabfit._progress import bar
from stabfit_common import check_input_file, write_text_atomic, writing

PROGRESS_SAMPLES = 100_000  # records this long take a second or more an iteration


def register(sub):
    """Add the ``fit`` sub-command."""
    p = sub.add_parser(
        "fit",
        help="fit the equations of motion to angle records",
        description="Output-error fit of the Note's equations (plus chosen effects) to one or "
        "more angles.csv records sharing one set of aerodynamic coefficients; writes fit.json "
        "and prints a summary. Records flown at different tunnel conditions take a rig each.",
    )
    add_records_arguments(p, "FIT", "output fit.json")
    p.add_argument(
        "--effects",
        default="",
        metavar="A,B",
        help=LazyHelp(
            lambda: (
                "effects to add to the model, comma-separated, from: "
                f"{effect_names()}; with records at several dynamic pressures also "
                "cma_varies_with_q, cmq_varies_with_q, cnb_varies_with_q, cnr_varies_with_q "
                "(docs/contracts.md)"
            )
        ),
    )
    p.add_argument(
        "--noise",
        default="auto",
        metavar="{auto,estimate,sigma}",  # fitting.NOISE_MODES, checked in run (no import here)
        help="noise model: sigma columns as relative weights (auto), ignore them (estimate), "
        "or take them as given (sigma)",
    )
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.set_defaults(handler=run)


def add_records_arguments(p, out_metavar, out_help):
    """Add ``ANGLES...``, the repeatable ``--rig`` and the required ``--out`` (fit, diagnose)."""
    p.add_argument("angles", nargs="+", metavar="ANGLES", help="angles.csv file(s)")
    add_rig_option(p)
    p.add_argument("--out", required=True, metavar=out_metavar, help=out_help)


def add_rig_option(p):
    """The repeatable ``--rig``: one rig.toml for all ANGLES, or one per ANGLES in order."""
    p.add_argument(
        "--rig",
        required=True,
        action="append",
        metavar="R",
        help="rig.toml; give it once for all ANGLES, or once per ANGLES in their order "
        "(releases at different tunnel conditions: the coefficients refer to the first rig)",
    )


def rig_files(args):
    """One rig path per angles file from the repeated ``--rig`` (InputError if they differ)."""
    from stabfit._checks import InputError, check_rig_file

    if len(args.rig) not in (1, len(args.angles)):
        raise InputError(
            f"--rig given {len(args.rig)} times for {len(args.angles)} angles files; give one "
            "rig for all, or one per ANGLES in the same order"
        )
    for path in dict.fromkeys(args.rig):
        check_rig_file(path)
    return list(args.rig) if len(args.rig) > 1 else list(args.rig) * len(args.angles)


def check_angles_files(paths):
    """Refuse an ANGLES that is no regular file, or one file given twice (any spelling).

    (Records identical in time and angles under other names are refused by the library,
    ``fitting.fit`` and ``fitting.diagnose``, for every entry point.)
    """
    from stabfit._checks import InputError

    seen = {}
    for path in paths:
        check_input_file(path, "angles file")
        try:
            info = os.stat(path)
        except OSError:
            continue  # the reader names what is wrong with the path
        key = (info.st_dev, info.st_ino)
        if key in seen:
            raise InputError(
                f"{seen[key]} and {path} are the same angles file: fitted twice it would "
                "count double, every sigma too small by sqrt 2; give each file once"
            )
        seen[key] = path


def load_rigs(paths):
    """The rigs of :func:`rig_files`, each file read once; returns (rigs, rig or list)."""
    import fitting

    loaded = {p: fitting.load_rig(p) for p in dict.fromkeys(paths)}
    rigs = [loaded[p] for p in paths]
    # provenance: one rig file stays a string (as before); several are listed per record
    return rigs, paths[0] if len(loaded) == 1 else list(paths)


def run(args):
    """Fit and write fit.json; exit 3 when the fit does not converge (nothing written)."""
    import fitting
    from stabfit._checks import InputError, check_records

    if args.noise not in fitting.NOISE_MODES:
        modes = ", ".join(fitting.NOISE_MODES)
        raise InputError(f"--noise {args.noise}: expected one of {modes}")
    paths = rig_files(args)
    check_angles_files(args.angles)
    with writing([args.out], args.force, inputs=[*dict.fromkeys(paths), *args.angles]):
        rigs, rig_label = load_rigs(paths)
        records = load_records(args.angles)
        check_records(records, args.angles)
        announce("fit")
        # a long record takes seconds an iteration: show them (a bar on a terminal only)
        long = sum(len(r) for r in records) >= PROGRESS_SAMPLES
        with bar("fit", None, unit="iteration") if long else nullcontext() as update:
            progress = (lambda _iteration, _cost: update(1)) if update else None
            result = fitting.fit(
                records, rigs, effects=args.effects, noise=args.noise, progress=progress
            )
        if not result:
            print(f"stabfit fit: error: {result.message}; nothing written", file=sys.stderr)
            return 3
        about = fitting.provenance(records, sources=args.angles, rig=rig_label)
        text = json.dumps(result.to_dict(provenance=about), indent=2, allow_nan=False) + "\n"
        write_text_atomic(args.out, text, args.force)
    print(result.report())
    return 0
