"""``stabfit calibrate``: camera intrinsics (``calibrate camera``) and, later, the rig.

``calibrate`` holds sub-commands of its own. ``camera`` is defined here; further ones (the
planned ``calibrate rig``: virtual-camera pose, zero angles, mark geometry) live in modules
``stabfit/_calibrate_*.py`` exposing ``register(calibrate_subparsers)``, found by name like the
top-level commands, so adding one touches no existing file.
"""

import importlib
import logging
import pkgutil
from pathlib import Path

import stabfit

logger = logging.getLogger(__name__)

#: ``--dictionary`` of a ChArUco board when none is given (OpenCV's sample boards').
_DICTIONARY = "DICT_6X6_250"

_CAMERA_HELP = """\
Calibrate the camera intrinsics from photos of a chessboard or ChArUco board and write the
[camera] table of docs/rig.md (width, height, matrix, distortion) with a [camera.calibration]
sub-table (reprojection errors, standard deviations, board, images used and rejected).
Images whose board is not found, or whose reprojection error is an outlier, are left out and
listed. IMAGES may be files or folders of images."""


def register(subparsers):
    """Add ``calibrate`` and its sub-commands to the top-level ``subparsers``."""
    parser = subparsers.add_parser(
        "calibrate",
        help="calibrate the camera (intrinsics) or the rig",
        description="Calibration sub-commands.",
    )
    sub = parser.add_subparsers(dest="calibrate_command", required=True, metavar="WHAT")
    _register_camera(sub)
    for info in sorted(pkgutil.iter_modules(stabfit.__path__), key=lambda m: m.name):
        if info.name.startswith("_calibrate_"):
            importlib.import_module(f"stabfit.{info.name}").register(sub)


def _register_camera(sub):
    p = sub.add_parser(
        "camera",
        help="camera intrinsics from chessboard or ChArUco photos",
        description=_CAMERA_HELP,
    )
    p.add_argument("images", nargs="+", metavar="IMAGES", help="image files or folders")
    board = p.add_argument_group("board (give --chessboard or --charuco)")
    board.add_argument("--chessboard", metavar="COLSxROWS", help="inner corners, e.g. 9x6")
    board.add_argument("--charuco", metavar="SXxSY", help="ChArUco squares, e.g. 5x7")
    board.add_argument("--square", metavar="S", help="square side (length unit of the rig)")
    board.add_argument("--marker", metavar="M", help="ChArUco marker side (same unit)")
    board.add_argument(
        "--dictionary", metavar="NAME", help=f"ChArUco's ArUco dictionary ({_DICTIONARY})"
    )
    board.add_argument(
        "--legacy-pattern",
        action="store_true",
        help="ChArUco board in the layout of OpenCV < 4.6 / calib.io (even row counts differ)",
    )
    p.add_argument("--out", metavar="CAMERA.toml", help="output file")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--fix-aspect-ratio", action="store_true", help="hold fx = fy (square pixels)")
    p.add_argument("--zero-tangent", action="store_true", help="hold p1 = p2 = 0")
    p.add_argument(
        "--k3",
        choices=("auto", "free", "fixed"),
        default="auto",
        help="k3 free, fixed at 0, or kept only when the BIC wants it (default auto)",
    )
    p.add_argument(
        "--mirrored",
        action="store_true",
        help="the rig looks through the mirror (mirrored = true): flip the images left-right "
        "so the intrinsics are the virtual camera's",
    )
    p.add_argument("--min-images", metavar="N", default="4", help="fewest usable images (4)")
    p.add_argument(
        "--outlier-factor",
        metavar="F",
        default="3",
        help="drop an image whose rms exceeds F x the median rms ... (3)",
    )
    p.add_argument("--outlier-floor", metavar="PX", default="1.5", help="... and PX pixels (1.5)")
    p.add_argument(
        "--subpix-window",
        metavar="PX",
        help="chessboard cornerSubPix half-window, at most half the corner spacing (default: a "
        "third of it)",
    )
    p.set_defaults(handler=run_camera)


def _number(text, option, kind=float):
    from tracking import InputError

    try:
        value = kind(text)
    except (TypeError, ValueError):
        raise InputError(f"{option} {text}: expected a number") from None
    return value


def _board_size(text, option, what):
    from tracking import InputError, parse_board_size

    size = parse_board_size(text, option)
    if min(size) < 3:  # OpenCV's detectors need 3 (findChessboardCorners: "bigger than 2")
        raise InputError(f"{option} {text}: each {what} count must be at least 3")
    return size


def _board_from_args(args):
    from tracking import BoardSpec, InputError

    if args.chessboard and args.charuco:
        raise InputError("give either --chessboard or --charuco, not both")
    if not (args.chessboard or args.charuco):
        raise InputError("no board: give --chessboard COLSxROWS or --charuco SXxSY with --square")
    if args.square is None:
        raise InputError("--square: the square side is required")
    square = _number(args.square, "--square")
    if args.chessboard:
        # the ChArUco options are refused rather than ignored: one given means the board was
        # meant to be a ChArUco board, and a chessboard run would calibrate on the wrong spec
        given = [
            option
            for option, value in (
                ("--marker", args.marker is not None),
                ("--dictionary", args.dictionary is not None),
                ("--legacy-pattern", args.legacy_pattern),
            )
            if value
        ]
        if given:
            raise InputError(f"{given[0]}: a chessboard has no markers; did you mean --charuco?")
        cols, rows = _board_size(args.chessboard, "--chessboard", "inner-corner")
        return BoardSpec.chessboard(cols, rows, square)
    sx, sy = _board_size(args.charuco, "--charuco", "square")
    if args.marker is None:
        raise InputError("--marker: a ChArUco board needs the marker side")
    marker = _number(args.marker, "--marker")
    dictionary = _DICTIONARY if args.dictionary is None else args.dictionary
    return BoardSpec.charuco(sx, sy, square, marker, dictionary, args.legacy_pattern)


def _expand_images(items):
    from tracking import IMAGE_SUFFIXES, InputError

    files = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(
                p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
            )
            if not found:
                raise InputError(f"{path}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise InputError(f"{path}: no such image file or folder")
    return files


def run_camera(args):
    """Handler of ``stabfit calibrate camera``; returns the exit code."""
    from stabfit_common import writing
    from tracking import InputError

    if not args.out:
        raise InputError("--out: give the output file, e.g. --out camera.toml")
    board = _board_from_args(args)
    min_images = _number(args.min_images, "--min-images", int)
    factor = _number(args.outlier_factor, "--outlier-factor")
    floor = _number(args.outlier_floor, "--outlier-floor")
    window = None
    if args.subpix_window is not None:
        window = _number(args.subpix_window, "--subpix-window", int)
        if window < 1:
            raise InputError(
                f"--subpix-window {args.subpix_window}: expected a half-size of at least 1 px"
            )
        if board.kind != "chessboard":  # refused rather than silently ignored
            raise InputError(
                "--subpix-window: only a chessboard's corners take it; OpenCV's ChArUco "
                "detector refines its own"
            )
    files = _expand_images(args.images)
    with writing([args.out], args.force, inputs=files):  # fail before the slow part
        return _calibrate_camera(args, files, board, window, factor, floor, min_images)


def _calibrate_camera(args, files, board, window, factor, floor, min_images):
    from stabfit_common import write_text_atomic
    from tracking import calibrate_camera

    calibration = calibrate_camera(
        files,
        board,
        names=[str(f) for f in files],
        mirrored=args.mirrored,
        subpix_half_window=window,
        fix_aspect_ratio=args.fix_aspect_ratio,
        zero_tangent=args.zero_tangent,
        k3=args.k3,
        outlier_factor=factor,
        outlier_floor_px=floor,
        min_images=min_images,
    )
    write_text_atomic(args.out, calibration.to_toml(), force=args.force)
    print(calibration.report())
    print(f"wrote {args.out}")
    return 0
