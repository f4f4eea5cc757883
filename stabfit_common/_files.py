"""Safe output: one writer per output, never over an input, never without ``--force``.

Every output path is written through a temporary sibling and a rename, while its writer
holds a lock (:func:`output_lock`): a second writer of the same path is refused with one
line naming the holder instead of silently replacing the first one's results.
"""

import contextlib
import os
import re
import shutil
import socket
import stat
import sys
import tempfile
import time
from pathlib import Path


class OutputExists(ValueError):
    """An output path exists and ``--force`` was not given (or may not be written at all)."""


class OutputBusy(OutputExists):
    """Another process is writing the same output."""


# -- paths ---------------------------------------------------------------------------------


def _os_line(path, exc):
    return f"{path}: {exc.strerror or exc}"


def _lexists(path):
    """Whether ``path`` exists (a dangling symlink counts); OS errors become one line."""
    try:
        os.lstat(path)
    except FileNotFoundError:
        return False
    except NotADirectoryError:
        raise OutputExists(f"{path}: a parent of this path is a file, not a folder") from None
    except OSError as exc:
        raise OutputExists(_os_line(path, exc) + "; choose another output path") from None
    return True


def check_writable(path, force, kind=None):
    """Refuse an output that may not be written, before any work.

    Parameters
    ----------
    path : path-like
        The output file or folder.
    force : bool
        Whether an existing output may be replaced.
    kind : {"file", "folder"}, optional
        What the output is, when known. A path written with a trailing separator
        (``newdir/``) names a folder and is refused for a file output; an existing output of
        the other kind is refused even with ``force``.

    Raises
    ------
    OutputExists
        With one line: the path exists and ``force`` is false (a dangling symbolic link
        counts), it exists as the other kind, its parent folder is missing, or the name is
        too long for the file system.
    """
    text = os.fspath(path)
    path = Path(path)
    if kind == "file" and text.endswith((os.sep, "/")):
        raise OutputExists(f"{text}: names a folder, but this output is a file; drop the '/'")
    if len(path.name.encode()) > 240:  # NAME_MAX is 255; leave room for the temporary prefix
        raise OutputExists(f"{text[:60]}...: file name too long; choose a shorter output name")
    exists = _lexists(path)
    if exists and not force:
        what = "is a dangling symbolic link" if not path.exists() else "already exists"
        raise OutputExists(f"{path}: {what}; pass --force to replace it")
    if exists and path.exists() and not path.is_symlink():
        if kind == "file" and path.is_dir():
            raise OutputExists(f"{path}: is a folder; --force replaces files only, give a file")
        if kind == "folder" and not path.is_dir():
            raise OutputExists(f"{path}: exists and is not a folder; choose another output")
    parent = path.absolute().parent
    if not parent.is_dir():
        raise OutputExists(f"{path}: folder {parent} does not exist; create it first")


def resolved_path(path):
    """``path`` resolved (links followed, ``..`` folded): the one way paths are compared.

    A symbolic link loop, which ``resolve`` refuses, gives the literal absolute path.
    """
    try:
        return Path(path).resolve()
    except (OSError, RuntimeError):  # a symlink loop: compare the literal path
        return Path(path).absolute()


def check_not_input(outputs, inputs):
    """Refuse an output that is, contains or lies inside one of the inputs (``--force`` or not).

    Parameters
    ----------
    outputs : iterable of path-like
    inputs : iterable of path-like
        Files and folders the command reads (the film, the rig, angle files, ...).
    """
    for out in outputs:
        if out is None:
            continue
        o = resolved_path(out)
        for item in inputs:
            if item is None:
                continue
            i = resolved_path(item)
            if o == i:
                raise OutputExists(f"{out}: is the input {item}; write the output elsewhere")
            if i.is_relative_to(o):
                raise OutputExists(f"{out}: contains the input {item}; write the output elsewhere")
            if o.is_relative_to(i):
                raise OutputExists(f"{out}: lies inside the input {item}; write it elsewhere")


def check_input_file(path, what="input"):
    """Refuse an input that is not a regular file (FIFO, device, socket, folder).

    A FIFO would block the read forever and a device like ``/dev/zero`` never ends; both are
    refused from their ``stat`` alone, without opening them.
    """
    mode = _input_mode(path, what)
    if mode is None:
        return
    if stat.S_ISDIR(mode):
        raise OutputExists(f"{path}: is a folder; the {what} must be a file")
    if not stat.S_ISREG(mode):
        raise OutputExists(f"{path}: is {_kind(mode)}, not a regular file; give the {what}")


def check_input_path(path, what="input"):
    """Like :func:`check_input_file`, but a folder is fine too."""
    mode = _input_mode(path, what)
    if mode is not None and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise OutputExists(f"{path}: is {_kind(mode)}, not a file or folder; give the {what}")


def _input_mode(path, what):
    try:
        return os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return None  # the reader of the input says what is missing, in its own words
    except OSError as exc:
        raise OutputExists(_os_line(path, exc) + f"; check the {what} path") from None


def _kind(mode):
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "a special file"


def escape_line(text):
    """``text`` with every character that could break a line (newline, tab, ...) escaped.

    Paths are user data: a newline in a film's name written raw into a ``#`` comment of
    angles.csv would start a data row.
    """
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


# -- file modes ----------------------------------------------------------------------------


def _umask():
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    # no /proc: read it by setting it (briefly process-wide)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode():
    """The mode a plain ``open()`` would give a new file (0o666 less the umask)."""
    return 0o666 & ~_umask()


def folder_mode():
    """The mode ``mkdir`` would give a new folder (0o777 less the umask)."""
    return 0o777 & ~_umask()


def make_temp_folder(path):
    """A new temporary sibling folder of ``path`` with the umask's mode (not mkdtemp's 0700)."""
    path = Path(path)
    tmp = Path(
        tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    )
    os.chmod(tmp, folder_mode())
    return tmp


def clean_stale(path):
    """Remove temporary siblings of ``path`` left by writers that died.

    Call it only while holding :func:`output_lock` of ``path``: no live writer can then own
    one of them. Only names this module makes for ``path`` itself match (not those of an
    output whose name merely starts the same).
    """
    path = Path(path).absolute()
    name = re.escape(path.name)
    pattern = re.compile(rf"\.{name}\.(\d+\.)?[a-z0-9_]+\.tmp|\.{name}\.old\.\d+\.\d+")
    with contextlib.suppress(OSError):
        for p in path.parent.iterdir():
            if not pattern.fullmatch(p.name):
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    p.unlink()


# -- the lock ------------------------------------------------------------------------------


def lock_path(path):
    """The lock file of an output: a hidden sibling ``.NAME.lock``."""
    path = Path(path).absolute()
    return path.with_name(f".{path.name}.lock")


#: How long a refused writer waits for the holder to write its name into the lock file [s]:
#: the holder writes it right after locking, so two writers started together can meet in
#: between (the name would be empty then).
HOLDER_WAIT = 1.0


def _holder(fd):
    """The holder named in a lock file (waiting up to :data:`HOLDER_WAIT` for it to appear)."""
    deadline = time.monotonic() + HOLDER_WAIT
    while True:
        text = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
        if text or time.monotonic() >= deadline:
            return text or "another process"
        time.sleep(0.02)


@contextlib.contextmanager
def output_lock(path):
    """Hold the single-writer lock of the output ``path`` for the block.

    The lock is ``flock`` on a hidden sibling file that names its holder (pid, host, command
    line, start time); the file is removed when the block ends, and the kernel drops the
    lock of a writer that dies, so a crash never leaves the output locked.

    Raises
    ------
    OutputBusy
        When another process holds it: one line naming that process.
    """
    import fcntl

    lock = lock_path(path)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, file_mode())
        except OSError as exc:
            raise OutputExists(_os_line(lock, exc) + "; cannot lock the output") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputBusy(
                f"{path}: being written by {escape_line(holder)}; wait for it to finish"
            ) from None
        # the holder before us may have removed the file between our open and our lock:
        # then we locked an orphan and must start again on the current file
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        command = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))
        holder = (
            f"pid {os.getpid()} on {socket.gethostname()} since "
            f"{time.strftime('%H:%M:%S')} ({command[:200]})"
        )
        os.write(fd, holder.encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


# -- writing -------------------------------------------------------------------------------


def write_text_atomic(path, text, force=False):
    """Write ``text`` to ``path`` through a temporary file and a rename.

    A reader never sees a half-written file, and a failure leaves nothing behind. The file
    gets the mode the umask gives a new file.
    """
    write_bytes_atomic(path, text.encode("utf-8"), force)


def write_bytes_atomic(path, data, force=False):
    """As :func:`write_text_atomic`, for bytes (a figure, an image)."""
    path = Path(path)
    check_writable(path, force, kind="file")
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.absolute().parent
    )
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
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
    check_writable(path, force, kind="folder")
    tmp = make_temp_folder(path.absolute())
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_folder(tmp, path)


def replace_folder(tmp, path):
    """Move the finished folder ``tmp`` to ``path``, replacing an old one only at the end."""
    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        path.unlink()
    if path.exists():
        old = path.with_name(f".{path.name}.old.{os.getpid()}.{time.monotonic_ns()}")
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, path)


@contextlib.contextmanager
def writing(outputs, force, inputs=(), kinds=None):
    """Check and lock every output for the block: the front door of each command.

    Parameters
    ----------
    outputs : sequence of path-like or None
        None entries are skipped.
    force : bool
    inputs : iterable of path-like
        Paths the command reads; an output may not be one, hold one or lie in one.
    kinds : sequence of {"file", "folder"}, optional
        Kind of each output (default files).
    """
    outputs = list(outputs)
    kinds = list(kinds or ["file"] * len(outputs))
    check_not_input(outputs, inputs)
    for out, kind in zip(outputs, kinds, strict=True):
        if out is not None:
            check_writable(out, force, kind)
    with contextlib.ExitStack() as stack:
        for out in outputs:
            if out is not None:
                stack.enter_context(output_lock(out))
                clean_stale(out)
        yield
