"""Bounds checked by the command line before any work.

One clear line instead of a traceback, a hang or an allocation of gigabytes.

The limits are those of a wind-tunnel film, generous by orders of magnitude: a release lasts
seconds to minutes, cameras run at up to some millions of frames per second, a gimbal turns
less than half a revolution, a rig file is a page of TOML.
"""

import math
import os

import stabfit_common
from stabfit_common import check_input_path

#: Frame rates accepted [frames/s]: below a frame a minute or above 10 million a second is
#: a typing error (or an unset value), not a camera.
FRAME_RATE_RANGE = (1.0 / 60.0, 1.0e7)
#: Largest rig file [bytes]: a rig is a page of TOML; anything larger is the wrong file.
MAX_RIG_BYTES = 1 << 20
#: Smallest and largest time step of a record [s] (10 million frames/s; a minute a frame),
#: and its longest span [s] (a day).
TIME_STEP_RANGE = (1.0e-7, 60.0)
MAX_SPAN_S = 86_400.0
#: Most frames `stabfit synth` renders in one call (about 20 minutes at 250 frames/s, some
#: 300 GB of PNG): more is a typing error in --duration.
MAX_SYNTH_FRAMES = 300_000


class InputError(stabfit_common.InputError):
    """Bad input found by the command line's own checks."""


def frame_rate(text):
    """The ``type`` of ``--frame-rate``: a finite rate inside :data:`FRAME_RATE_RANGE`."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of frames/s, got {text!r}") from None
    check_frame_rate(value, "--frame-rate", argparse.ArgumentTypeError)
    return value


def add_frame_rate(parser):
    """Add ``--frame-rate FPS`` (for folders and videos) to a sub-command's parser."""
    parser.add_argument(
        "--frame-rate",
        type=frame_rate,
        metavar="FPS",
        help="frame rate for folders and videos (default: the rig's [camera] frame_rate)",
    )


def add_film_arguments(parser, name, metavar, help, rig_help, out_metavar, out_help):
    """Add the positional input ``name`` and the required ``--rig R`` and ``--out``.

    The film or campaign of ``track``, ``run`` and ``batch`` with its rig and output.
    """
    parser.add_argument(name, metavar=metavar, help=help)
    parser.add_argument("--rig", required=True, metavar="R", help=rig_help)
    parser.add_argument("--out", required=True, metavar=out_metavar, help=out_help)


def pipeline_options(args):
    """The options ``run`` and ``batch`` both pass on to the pipeline, from their arguments."""
    return {"workers": args.workers, "frame_rate": args.frame_rate, "force": args.force}


def check_frame_rate(value, where, error=InputError):
    """Refuse a frame rate that is not finite or outside :data:`FRAME_RATE_RANGE`."""
    low, high = FRAME_RATE_RANGE
    if not (math.isfinite(value) and low <= value <= high):
        raise error(
            f"{where} = {value!r}: expected a frame rate between {low:.3g} and {high:.3g} frames/s"
        )


def check_rig_file(path):
    """Refuse a rig that is not a regular file, is too large, or nests too deeply for TOML.

    The rig's own readers (``fitting.load_rig``, ``tracking.load_geometry``) then see only
    a page of text; a deeply nested table would otherwise reach Python's recursion limit.
    """
    import tomllib

    check_input_path(path, "rig file")  # a FIFO or device is refused unopened
    if not os.path.isfile(path):
        return  # missing or a folder: the rig readers' own message
    with open(path, "rb") as f:
        data = f.read(MAX_RIG_BYTES + 1)
    if len(data) > MAX_RIG_BYTES:
        raise InputError(
            f"{path}: larger than {MAX_RIG_BYTES >> 10} KiB; a rig.toml is a page of text, "
            "check the path"
        )
    try:
        parsed = tomllib.loads(data.decode("utf-8"))
    except RecursionError:
        raise InputError(f"{path}: TOML nested too deeply; check the rig file") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        return  # the rig readers say precisely what is wrong
    camera = parsed.get("camera")
    if isinstance(camera, dict) and isinstance(camera.get("frame_rate"), int | float):
        rate = float(camera["frame_rate"])
        if rate > 0:  # a non-positive one is the geometry reader's message
            check_frame_rate(rate, f"{path}: [camera] frame_rate")


def check_records(records, paths):
    """Refuse records whose time steps are far outside a wind-tunnel release.

    (Angles and sigmas beyond half a turn are refused by ``fitting.load_record`` itself,
    for the library and the command line alike: one bound, docs/contracts.md.)

    Parameters
    ----------
    records : sequence of fitting.Record
    paths : sequence of path-like
        The file of each record (named in the message).
    """
    import numpy as np

    for record, path in zip(records, paths, strict=True):
        t = np.asarray(record.t, float)
        if len(t) > 1:
            steps = np.diff(t)
            low, high = TIME_STEP_RANGE
            for bad, what in ((steps < low, "shorter"), (steps > high, "longer")):
                if bad.any():
                    k = int(np.flatnonzero(bad)[0])
                    bound = low if what == "shorter" else high
                    raise InputError(
                        f"{path}: time step {steps[k]:.3g} s after t = {float(t[k])!r} s (sample "
                        f"{k + 1}) is {what} than {bound:g} s; check the t_s column and its unit"
                    )
            if t[-1] - t[0] > MAX_SPAN_S:
                raise InputError(
                    f"{path}: the record spans {t[-1] - t[0]:.3g} s, more than a day; check t_s"
                )


def check_synth_size(duration, rate):
    """Refuse a synth scenario of more frames than we render (synth checks the sign)."""
    if not (math.isfinite(duration) and duration > 0):
        return
    frames = duration * rate
    if frames > MAX_SYNTH_FRAMES:
        raise InputError(
            f"--duration {duration:g}: {frames:.3g} frames at {rate:g} frames/s is more than "
            f"{MAX_SYNTH_FRAMES} (about {MAX_SYNTH_FRAMES / rate:.0f} s); render it in parts"
        )


def check_frame_names(source):
    """Refuse a folder of frames whose file names number a frame beyond int64.

    Frame numbers are stored as 64-bit integers (angles.csv's ``frame`` column); a longer
    run of digits is no camera's counter.
    """
    import re
    from pathlib import Path

    folder = Path(source)
    if (folder / "frames").is_dir():
        folder = folder / "frames"
    if not folder.is_dir():
        return
    limit = 2**63 - 1  # int64
    with os.scandir(folder) as entries:
        for entry in entries:
            for digits in re.findall(r"\d+", entry.name):
                if len(digits) > 18 and int(digits) > limit:
                    raise InputError(
                        f"{entry.path}: frame number {digits[:12]}... is beyond a 64-bit "
                        "integer; rename the frame files"
                    )
