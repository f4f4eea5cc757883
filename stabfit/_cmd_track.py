"""``stabfit track SOURCE --rig R --out angles.csv [--overlay DIR] [--workers N] [--force]``."""

import sys

from stabfit._checks import add_film_arguments, add_frame_rate
from stabfit._kernels import announce
from stabfit_common import (
    OutputExists,
    atomic_directory,
    check_input_path,
    escape_line,
    resolved_path,
    write_text_atomic,
    writing,
)


def register(sub):
    """Add the ``track`` sub-command."""
    p = sub.add_parser(
        "track",
        help="read alpha and beta off every frame of a film",
        description="Detect the reference marks of every frame (spot-model fit), remove the "
        "film jitter from the tunnel fiducials, solve alpha and beta through the rig's camera "
        "and write angles.csv with per-frame sigmas and a quality flag. SOURCE is a folder of "
        "frames, a synth output folder, a video, a .cine or a .mraw/.cih/.cihx file.",
    )
    add_film_arguments(p, "source", "SOURCE", "the film", "rig.toml with the geometry tables",
                       "ANGLES", "output angles.csv")  # fmt: skip
    p.add_argument("--overlay", metavar="DIR", help="write annotated frames into this new folder")
    p.add_argument(
        "--overlay-frames",
        metavar="I,J,...",
        help="frame numbers to annotate (default: 8 spread over the run and the first flagged)",
    )
    p.add_argument("--workers", type=int, default=1, metavar="N", help="processes (default 1)")
    add_frame_rate(p)
    p.add_argument(
        "--keep-repeats",
        action="store_true",
        help="track frames identical to the one before instead of flagging them duplicate "
        "(noise-free footage of a still model)",
    )
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def _overlay_rows(result, spec):
    import numpy as np

    import tracking as tt

    if not spec:
        return tt.default_overlay_rows(result)
    from tracking import InputError

    try:
        wanted = [int(v) for v in spec.split(",") if v.strip()]
    except ValueError:
        raise InputError(
            f"--overlay-frames: expected frame numbers separated by commas, got {spec!r}"
        ) from None
    rows = []
    for number in wanted:
        hit = np.flatnonzero(result.frame == number)
        if not len(hit):
            raise InputError(
                f"--overlay-frames: frame {number} is not in the film (frames "
                f"{int(result.frame[0])}..{int(result.frame[-1])}); nothing written"
            )
        rows.append(int(hit[0]))
    return rows


def run(args):
    """Track the film and write angles.csv (and overlays); nothing is written on bad input."""
    from stabfit._checks import InputError, check_frame_names, check_rig_file

    if args.workers < 1:
        raise InputError(f"--workers: expected a positive integer, got {args.workers}")
    check_rig_file(args.rig)
    check_input_path(args.source, "film")
    check_frame_names(args.source)
    if args.overlay and resolved_path(args.overlay) == resolved_path(args.out):
        raise OutputExists(f"{args.overlay}: --overlay and --out must be different paths")
    outputs, inputs = [args.out, args.overlay], [args.source, args.rig]
    with writing(outputs, args.force, inputs, ["file", "folder"]):
        return _track(args)


def _track(args):
    import fitting
    from stabfit._pipeline import angles_record
    from stabfit._run_one import open_film
    from tracking import TrackOptions, load_geometry, track, write_overlays

    geometry = load_geometry(args.rig)
    announce("track")
    with open_film(args.source, geometry, args.frame_rate) as source:
        progress = None
        bar = None
        if not args.quiet:
            from tqdm import tqdm

            bar = tqdm(
                total=source.n_frames, unit="frame", desc="track", file=sys.stderr, leave=False
            )
            progress = bar.update
        try:
            options = TrackOptions(flag_repeats=not args.keep_repeats)
            result = track(
                source, geometry, options=options, workers=args.workers, progress=progress
            )
        finally:
            if bar is not None:
                bar.close()
        if not result.tracked.any():
            print(
                f"stabfit track: error: {args.source}: {result.summary()}; no frame could be "
                "tracked, nothing written (check the film and the rig's marks)",
                file=sys.stderr,
            )
            return 3
        rows = _overlay_rows(result, args.overlay_frames) if args.overlay else []
        record = angles_record(result)
        comments = [
            f"stabfit track: {escape_line(result.source)}",
            f"rig: {escape_line(args.rig)}",
            f"{escape_line(result.summary())}",
            "quality: ok | partial (fewer marks) | unregistered (jitter not removed) | "
            "lost | unreadable | duplicate (empty angles for the last three)",
        ]
        if args.overlay:
            with atomic_directory(args.overlay, args.force) as tmp:
                write_overlays(source, geometry, result, rows, tmp)
    write_text_atomic(args.out, fitting.record_csv(record, comments), args.force)
    print(result.summary())
    return 0
