"""Progress bars of the command line (tqdm on stderr, only on a terminal)."""

import contextlib
import sys


@contextlib.contextmanager
def bar(desc, total, unit="frame", scale=False):
    """A tqdm progress bar on stderr; yields its ``update(n)``, or None off a terminal.

    Off a terminal (a log file, a pipe, a test) the bar would be noise, so there is none and
    the caller's stage lines carry the progress.

    Parameters
    ----------
    desc : str
        Label in front of the bar.
    total : int or None
        Steps expected.
    unit : str
    scale : bool
        Show large counts with SI prefixes (bytes as kB, MB).
    """
    if not sys.stderr.isatty():
        yield None
        return
    from tqdm import tqdm

    with tqdm(
        total=total, desc=desc, unit=unit, unit_scale=scale, file=sys.stderr, leave=False
    ) as b:
        yield b.update
