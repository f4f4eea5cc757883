"""Safe output: never overwrite without ``--force``, always write atomically."""

import contextlib
import os
import shutil
import tempfile
from pathlib import Path


class OutputExists(ValueError):
    """An output path exists and ``--force`` was not given."""


def check_writable(path, force):
    """Refuse an existing output unless ``force``; refuse a missing parent folder.

    Parameters
    ----------
    path : path-like
        The output file or folder.
    force : bool
        Whether an existing output may be replaced.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputExists(f"{path}: already exists; pass --force to replace it")
    parent = path.absolute().parent
    if not parent.is_dir():
        raise OutputExists(f"{path}: folder {parent} does not exist; create it first")


def write_text_atomic(path, text, force=False):
    """Write ``text`` to ``path`` through a temporary file and a rename.

    A reader never sees a half-written file, and a failure leaves nothing behind.
    """
    path = Path(path)
    check_writable(path, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.absolute().parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_directory(path, force=False):
    """Yield a temporary sibling folder that becomes ``path`` only if the block succeeds.

    On failure the temporary folder is removed and an existing ``path`` is left untouched.
    """
    path = Path(path)
    check_writable(path, force)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.absolute().parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if path.exists():
        old = path.with_name(f".{path.name}.old.{os.getpid()}")
        os.replace(path, old)
        os.replace(tmp, path)
        if old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink()
    else:
        os.replace(tmp, path)
