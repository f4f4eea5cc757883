"""``stabfit diagnose ANGLES... --rig R [--rig R2 ...] --out diagnosis.json [--report DIR]``."""

import json
import sys

from stabfit._cmd_fit import add_records_arguments, check_angles_files, load_rigs, rig_files
from stabfit._kernels import announce
from stabfit_common import (
    OutputExists,
    atomic_directory,
    resolved_path,
    write_text_atomic,
    writing,
)


def register(sub):
    """Add the ``diagnose`` sub-command."""
    p = sub.add_parser(
        "diagnose",
        help="name what the equations of motion miss, and what modelling it gains",
        description="Fit the baseline equations to one or more angles.csv records (one rig for "
        "all, or one per record at different tunnel conditions), test the residuals, select "
        "effects from the vocabulary by likelihood ratio, and write diagnosis.json (and an "
        "HTML report); prints the verdict and the candidate table. A record too short to "
        "judge gets a statement instead of a verdict (exit 0); a baseline fit that fails "
        "writes nothing (exit 3).",
    )
    add_records_arguments(p, "DIAGNOSIS", "output diagnosis.json")
    p.add_argument(
        "--report", metavar="DIR", help="write the HTML report and its figures into this new folder"
    )
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(handler=run)


def run(args):
    """Diagnose and write diagnosis.json (and the report); nothing is written on failure."""
    from stabfit._checks import check_records

    if args.report:
        report, out = resolved_path(args.report), resolved_path(args.out)
        if report == out:
            raise OutputExists(f"{args.report}: --report and --out must be different paths")
        if report in out.parents:  # the report's folder is written whole, over what it held
            raise OutputExists(
                f"--out {args.out}: inside --report {args.report}, which the report replaces "
                "whole; write diagnosis.json outside the report folder"
            )
    paths = rig_files(args)
    check_angles_files(args.angles)
    inputs = [*dict.fromkeys(paths), *args.angles]
    with writing([args.out, args.report], args.force, inputs, ["file", "folder"]):
        return _diagnose(args, paths, check_records)


def _diagnose(args, paths, check_records):
    import fitting
    from stabfit._inputs import diagnosis_dict, load_records

    rigs, rig_label = load_rigs(paths)
    records = load_records(args.angles)
    check_records(records, args.angles)
    announce("diagnose")
    diagnosis = fitting.diagnose(records, rigs)
    if diagnosis.baseline is None or not diagnosis.baseline:
        print(f"stabfit diagnose: error: {diagnosis.summary} Nothing written.", file=sys.stderr)
        return 3
    about = fitting.provenance(records, sources=args.angles, rig=rig_label)
    text = json.dumps(diagnosis_dict(diagnosis, about), indent=2, allow_nan=False) + "\n"
    if args.report:
        # matplotlib only for a report (~1.3 s of imports)
        from fitting import write_report

        # the report folder appears only if the JSON was written too
        with atomic_directory(args.report, args.force) as tmp:
            write_report(diagnosis, tmp, provenance=about)
            write_text_atomic(args.out, text, args.force)
    else:
        write_text_atomic(args.out, text, args.force)
    print(diagnosis.report())
    return 0
