"""Full-page screenshots of stabfit report pages with headless Chromium.

    python tools/report_screenshots.py REPORT.html [REPORT.html ...] --out DIR [--width 1400]
    python tools/report_screenshots.py --two-records --out DIR

Each page becomes ``DIR/<folder>_<name>.png`` (e.g. ``run_report.png`` for
``demo-out/run/report.html``), cut into ``..._part<k>.png`` slices of 1600 px as well, so a
reader or an image viewer sees each figure at full size. ``--two-records`` first writes the
report of a two-record diagnosis (two releases with hidden dry pitch friction, made by
synth) into ``DIR/two-records/`` and shoots that. Needs ``chromium`` (or
``chromium-browser``, ``google-chrome``) on the PATH; Debian/Ubuntu:
``apt-get install chromium``.
"""

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: Tall enough for any report; the white below the page is cut off afterwards.
MAX_HEIGHT = 16000
SLICE = 1600


def find_browser():
    """Path of a Chromium-like browser, or None."""
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(page, png, width=1400, browser=None):
    """Render ``page`` (an HTML file) into ``png``, cropped to the page's height.

    Returns
    -------
    list of Path
        The full screenshot followed by its slices.
    """
    from PIL import Image

    browser = browser or find_browser()
    if browser is None:
        raise FileNotFoundError("no chromium on the PATH (apt-get install chromium)")
    page, png = Path(page).absolute(), Path(png)
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             f"--user-data-dir={profile}", f"--window-size={width},{MAX_HEIGHT}",
             f"--screenshot={png.absolute()}", page.as_uri()],
            check=True, capture_output=True, timeout=120,
        )  # fmt: skip
    image = Image.open(png).convert("RGB")
    grey = image.convert("L").point(lambda v: 255 if v > 250 else 0)
    # the last row that is not white (+ a margin) is the end of the page
    inverted = Image.eval(grey, lambda v: 255 - v)
    box = inverted.getbbox()
    bottom = min(image.height, (box[3] if box else image.height) + 40)
    image = image.crop((0, 0, image.width, bottom))
    image.save(png)
    out = [png]
    for k, top in enumerate(range(0, bottom, SLICE)):
        part = png.with_name(f"{png.stem}_part{k}.png")
        image.crop((0, top, image.width, min(top + SLICE, bottom))).save(part)
        out.append(part)
    return out


def two_record_report(folder):
    """Write the report of a two-record diagnosis (synth releases) into ``folder``."""
    import numpy as np

    import fitting
    from fitting import write_report
    from synth import TABLE1_SIMULATION, simulate

    rig = fitting.default_rig()
    records = []
    for k, (alpha, beta) in enumerate(((28.0, 26.0), (-18.0, 15.0))):
        rng = np.random.default_rng(100 + k)
        motion = simulate(TABLE1_SIMULATION, initial=np.radians([alpha, 0.0, beta, 0.0]),
                          effects={"coulomb_friction_pitch": {"F": 0.2}}, duration=3.0,
                          frame_rate=250.0)  # fmt: skip
        noise = np.radians(0.03)
        n = len(motion.t)
        records.append(fitting.record_from_arrays(
            motion.t, motion.alpha + rng.normal(0, noise, n),
            motion.beta + rng.normal(0, noise, n), name=f"release_{k + 1}"))  # fmt: skip
    diagnosis = fitting.diagnose(records, rig)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    about = fitting.provenance(records, sources=["synth: two releases, dry pitch friction"],
                               rig="seed rig")  # fmt: skip
    return write_report(diagnosis, folder, provenance=about)


def main(argv=None):
    """Command line: shoot the pages given (and a two-record report); returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("pages", nargs="*", metavar="REPORT.html")
    parser.add_argument("--out", required=True, metavar="DIR")
    parser.add_argument("--width", type=int, default=1400, help="window width [px]")
    parser.add_argument("--two-records", action="store_true",
                        help="also write and shoot a two-record diagnosis report")  # fmt: skip
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pages = [Path(p) for p in args.pages]
    if args.two_records:
        pages.append(two_record_report(out / "two-records"))
    if not pages:
        parser.error("give REPORT.html files or --two-records")
    for page in pages:
        if not page.is_file():
            print(f"{page}: no such report page", file=sys.stderr)
            return 2
        png = out / f"{page.parent.name}_{page.stem}.png"
        files = screenshot(page, png, args.width)
        print(f"{page} -> {files[0]} ({len(files) - 1} slices)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
