"""The command line against a hostile or careless user (issue "Nothing lost, ever").

Every case of the catalogue: the exit code, exactly one line on stderr, no traceback, nothing
written anywhere in the work folder (hidden files included), the inputs byte for byte
untouched (hashed before and after). Then the cases that are not one-line refusals: the
single-writer lock, stale temporary folders, file modes, escaped comments, stable run names.
"""

import hashlib
import os
import stat
import time
from pathlib import Path

import numpy as np
import pytest

import fitting
from conftest import TABLE1, reference_motion
from stabfit._discover import CLASH, discover, run_name
from stabfit._run_folder import build_run_folder
from stabfit.cli import main
from stabfit_common import OutputExists, output_lock


def _rig_text():
    from synth._output import resolve_rig

    return resolve_rig(None).to_toml(header=("seed rig",))


def _angles_csv(path, alpha=None, t=None):
    """A clean Table-1 release (1.2 s at 250 frames/s, 0.01 deg noise) as angles.csv."""
    rng = np.random.default_rng(5)
    t = np.arange(300) / 250.0 if t is None else t
    x = reference_motion(TABLE1, np.arange(300) / 250.0, np.radians([20.0, 0.0, 20.0, 0.0]))
    a = x[:, 0] + rng.normal(0, 1.7e-4, 300) if alpha is None else alpha
    b = x[:, 2] + rng.normal(0, 1.7e-4, 300)
    record = fitting.record_from_arrays(t, a, b)
    path.write_text(fitting.record_csv(record), encoding="utf-8")
    return a


def _tree(folder):
    """Every path under ``folder`` (hidden ones too) with a hash of each file's bytes."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            rel = str(p.relative_to(folder))
            if p.is_symlink():
                out[rel] = "-> " + os.readlink(p)
            elif p.is_file() and stat.S_ISREG(p.stat().st_mode):
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
            else:
                out[rel] = "dir" if p.is_dir() else "special"
    return out


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """The inputs every case may use, in one folder."""
    w = tmp_path_factory.mktemp("faults")
    rig = w / "rig.toml"
    rig.write_text(_rig_text(), encoding="utf-8")
    _angles_csv(w / "a.csv")
    t = np.arange(300) / 250.0
    # angles beyond half a turn: written by hand (the library refuses to build such a record)
    lines = (w / "a.csv").read_text().splitlines()
    for name, cell in (("big_angle.csv", "1000.0"), ("huge_cell.csv", "1e308")):
        cells = lines[51].split(",")
        cells[1] = cell
        (w / name).write_text("\n".join([*lines[:51], ",".join(cells), *lines[52:]]) + "\n")
    _angles_csv(w / "long_step.csv", t=t * 1e300)
    _angles_csv(w / "short_step.csv", t=t * 1e-300)
    (w / "data").mkdir()
    _angles_csv(w / "data" / "b.csv")
    (w / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    (w / "slow_rig.toml").write_text(
        _rig_text().replace("frame_rate = 250.0", "frame_rate = 1e-300")
    )
    assert "1e-300" in (w / "slow_rig.toml").read_text()
    # a film folder: two frames (every refusal below happens before a frame is read)
    film = w / "film"
    (film / "frames").mkdir(parents=True)
    img = np.full((480, 640), 90, np.uint8)
    import cv2

    for i in range(2):
        cv2.imwrite(str(film / "frames" / f"frame_{i:06d}.png"), img)
    (w / "blank").mkdir()
    for i in range(12):
        cv2.imwrite(str(w / "blank" / f"frame_{i:06d}.png"), img)
    (w / "far").mkdir()
    cv2.imwrite(str(w / "far" / "frame_000000.png"), img)
    cv2.imwrite(str(w / "far" / ("frame_" + "9" * 25 + ".png")), img)
    (w / "outdir").mkdir()
    (w / "outdir" / "rig.toml").write_text(_rig_text())
    (w / "a_folder").mkdir()
    os.symlink(w / "nowhere", w / "dangling")
    os.mkfifo(w / "fifo")
    return w


LONG = "x" * 300
CATALOGUE = [
    # (command, exit code, text of the one stderr line)
    ("fit {w}/a.csv --rig {w}/rig.toml --out {w}/a.csv --force", 2, "is the input"),
    ("fit {w}/data/b.csv --rig {w}/rig.toml --out {w}/data --force", 2, "contains the input"),
    (
        "diagnose {w}/data/b.csv --rig {w}/rig.toml --out {w}/d.json --report {w}/data --force",
        2,
        "contains the input",
    ),  # fmt: skip
    ("fit {w}/a.csv --rig {w}/rig.toml --out {w}/data --force", 2, "is a folder"),
    ("fit {w}/data/b.csv --rig {w}/rig.toml --out {w}/data/b.csv/x", 2, "lies inside"),
    ("run {w}/film --rig {w}/rig.toml --out {w}/film --force", 2, "is the input"),
    ("run {w}/film --rig {w}/rig.toml --out {w}/film/frames/x", 2, "lies inside the input"),
    ("run {w}/film/frames --rig {w}/rig.toml --out {w}/film --force", 2, "contains the input"),
    ("run {w}/film --rig {w}/outdir/rig.toml --out {w}/outdir --force", 2, "contains the input"),
    ("batch {w}/data --rig {w}/rig.toml --out {w}/data --force", 2, "is or contains the campaign"),
    ("batch {w}/data --rig {w}/rig.toml --out {w}", 2, "contains the input"),
    ("batch {w} --rig {w}/rig.toml --out {w}/film/x", 2, "lies inside a run of the campaign"),
    ("fit {w}/a.csv --rig {w}/rig.toml --out {w}/dangling", 2, "dangling symbolic link"),
    ("fit {w}/a.csv --rig {w}/rig.toml --out {w}/newdir/", 2, "names a folder"),
    ("fit {w}/a.csv --rig {w}/rig.toml --out {w}/a_folder --force", 2, "is a folder"),
    ("fit {w}/a.csv --rig {w}/rig.toml --out {w}/" + LONG, 2, "file name too long"),
    ("run {w}/film --rig {w}/rig.toml --out {w}/" + LONG, 2, "file name too long"),
    ("fit {w}/fifo --rig {w}/rig.toml --out {w}/f.json", 2, "is a FIFO"),
    ("fit {w}/a.csv --rig {w}/fifo --out {w}/f.json", 2, "is a FIFO"),
    ("track {w}/fifo --rig {w}/rig.toml --out {w}/f.csv", 2, "is a FIFO"),
    ("run {w}/fifo --rig {w}/rig.toml --out {w}/o", 2, "is a FIFO"),
    ("fit /dev/zero --rig {w}/rig.toml --out {w}/f.json", 2, "is a device"),
    ("diagnose {w}/a.csv --rig /dev/zero --out {w}/f.json", 2, "is a device"),
    ("fit {w}/a.csv --rig {w}/deep.toml --out {w}/f.json", 2, "nested too deeply"),
    ("track {w}/film --rig {w}/slow_rig.toml --out {w}/f.csv", 2, "[camera] frame_rate"),
    ("synth --out {w}/s --duration 1e7 --quiet", 2, "render it in parts"),
    ("run {w}/film --rig {w}/rig.toml --out {w}/o --frame-rate -1", 2, "expected a frame rate"),
    ("run {w}/film --rig {w}/rig.toml --out {w}/o --frame-rate 0", 2, "expected a frame rate"),
    ("track {w}/film --rig {w}/rig.toml --out {w}/o --frame-rate 1e-300", 2, "a frame rate"),
    ("batch {w} --rig {w}/rig.toml --out {w}/o --frame-rate nan", 2, "expected a frame rate"),
    ("fit {w}/big_angle.csv --rig {w}/rig.toml --out {w}/f.json", 2, "line 52: alpha = 1000 rad"),
    ("diagnose {w}/huge_cell.csv --rig {w}/rig.toml --out {w}/f.json", 2, "alpha = 1e+308 rad"),
    ("diagnose {w}/long_step.csv --rig {w}/rig.toml --out {w}/f.json", 2, "longer than 60 s"),
    ("fit {w}/short_step.csv --rig {w}/rig.toml --out {w}/f.json", 2, "shorter than 1e-07 s"),
    ("track {w}/far --rig {w}/rig.toml --out {w}/f.csv", 2, "beyond a 64-bit integer"),
    ("run {w}/far --rig {w}/rig.toml --out {w}/o", 2, "beyond a 64-bit integer"),
    ("track {w}/blank --rig {w}/rig.toml --out {w}/f.csv --quiet", 3, "no frame could be tracked"),
]


@pytest.mark.parametrize(("command", "code", "expected"), CATALOGUE)
def test_one_line_nothing_written_inputs_untouched(work, capsys, command, code, expected):
    before = _tree(work)
    argv = command.format(w=work).split()
    assert main(argv) == code
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    # tracking logs a warning per blank frame; the error is the one line of stabfit itself
    lines = [e for e in err if e.startswith("stabfit")]
    assert len(lines) == 1 and expected in lines[0], captured.err
    assert "Traceback" not in captured.err
    assert _tree(work) == before  # nothing written, nothing changed, no lock or temp left


def test_newline_in_a_path_is_escaped_in_comments(tmp_path):
    """A newline in the film's and the rig's path stays inside its comment line (angles.csv
    is still valid)."""
    from test_pipeline import make_campaign

    campaign, rig = make_campaign(tmp_path.parent / "stabfit_campaign")  # shared with test_pipeline
    import shutil

    film = tmp_path / "odd\nname"
    film.mkdir()
    shutil.copytree(campaign / "run_a" / "frames", film / "frames")
    odd_rig = tmp_path / "odd\nrig.toml"
    shutil.copyfile(rig, odd_rig)
    out = tmp_path / "angles.csv"
    assert main(["track", str(film), "--rig", str(odd_rig), "--out", str(out), "--quiet"]) == 0
    record = fitting.load_record(out)  # the contract reader accepts it
    assert any("odd\\nname" in c for c in record.comments), record.comments
    assert any("odd\\nrig.toml" in c for c in record.comments), record.comments
    assert len(record) == len(list((film / "frames").iterdir()))


def test_second_writer_refused_naming_the_holder(work, tmp_path, capsys):
    out = tmp_path / "fit.json"
    with output_lock(out):
        argv = ["fit", str(work / "a.csv"), "--rig", str(work / "rig.toml"), "--out", str(out)]
        code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert f"being written by pid {os.getpid()}" in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


def test_stale_temporaries_of_dead_writers_are_cleaned(work, tmp_path):
    """Temp folders and files of a killed writer of the same output go with the next write;
    those of another output (even one whose name starts the same) stay."""
    out = tmp_path / "fit.json"
    dead = [tmp_path / ".fit.json.4242.k3j_x9a0.tmp", tmp_path / ".fit.json.old.4242.17"]
    dead[0].mkdir()
    (dead[0] / "half.json").write_text("{")
    dead[1].write_text("old")
    other = tmp_path / ".fit.json.b.4242.abcdefgh.tmp"
    other.mkdir()
    argv = ["fit", str(work / "a.csv"), "--rig", str(work / "rig.toml"), "--out", str(out)]
    assert main(argv) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["fit.json", other.name])


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_file_modes_follow_the_umask(work, tmp_path, mask):
    old = os.umask(mask)
    try:
        out = tmp_path / "fit.json"
        argv = ["fit", str(work / "a.csv"), "--rig", str(work / "rig.toml"), "--out", str(out)]
        assert main(argv) == 0
        assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask
        # a run folder and its files (through the run builder, with a trivial run)
        folder = tmp_path / "run"
        row = _trivial_run(folder, {"id": 1})
        assert row["status"] == "ok"
        assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~mask
        for p in folder.iterdir():
            assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask, p
    finally:
        os.umask(old)


def _trivial_run(folder, identity):
    """A run through the run-folder builder whose work is writing one small fit.json."""
    from stabfit._run_folder import empty_row

    row = empty_row(folder.name, "film")

    def work(tmp, written):
        (Path(tmp) / "fit.json").write_text("{}\n")
        written.append("fit.json")
        row["status"] = "ok"

    return build_run_folder(folder, identity, row, False, work)


def test_deleted_output_is_named_not_blamed_on_changed_inputs(tmp_path):
    folder = tmp_path / "run"
    assert _trivial_run(folder, {"id": 1})["status"] == "ok"
    assert _trivial_run(folder, {"id": 1})["skipped"]
    (folder / "fit.json").unlink()
    row = _trivial_run(folder, {"id": 1})
    assert row["status"] == "exists"
    assert "incomplete run of these inputs (fit.json missing" in row["message"]
    row = _trivial_run(folder, {"id": 2})
    assert "other inputs (id changed)" in row["message"]


def test_run_folder_names_are_stable_and_clashes_named(tmp_path):
    camp = tmp_path / "camp"
    camp.mkdir()
    for name in ("a b", "plain", "r1"):
        (camp / name).mkdir()
    names = {p.name: n for n, p, _ in discover(camp)}
    assert names["plain"] == "plain" and names["a b"] == run_name("a b") != "a_b"
    # entries coming and going never rename another run
    (camp / "a_b").mkdir()
    (camp / "a  b").mkdir()
    (camp / "r1.avi").write_bytes(b"")
    entries = {p.name: (n, reason) for n, p, reason in discover(camp)}
    assert entries["a b"][0] == names["a b"] and entries["plain"][0] == "plain"
    assert len({n for n, _ in entries.values()}) == len(entries) - 1  # only r1 / r1.avi share
    for name, other in (("r1", "'r1.avi'"), ("r1.avi", "'r1'")):
        reason = entries[name][1]
        assert reason.startswith(CLASH) and other in reason and "rename one" in reason


def test_symlink_loops_and_special_files_in_a_campaign_are_rows(tmp_path):
    camp = tmp_path / "camp"
    camp.mkdir()
    os.symlink(camp / "loop_b", camp / "loop_a")
    os.symlink(camp / "loop_a", camp / "loop_b")
    os.mkfifo(camp / "pipe")
    rows = {n: reason for n, _, reason in discover(camp)}
    assert set(rows) == {"loop_a", "loop_b", "pipe"}
    assert all("not a file or folder" in r for r in rows.values())


def test_lock_is_released_by_a_dead_holder(tmp_path):
    """flock dies with its process: a crashed writer never leaves the output locked."""
    import subprocess
    import sys

    out = tmp_path / "x.json"
    code = (
        "import os, sys, time; from stabfit_common import output_lock\n"
        f"with output_lock({str(out)!r}):\n"
        "    print('held', flush=True); time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(OutputExists, match=f"being written by pid {proc.pid}"):
            with output_lock(out):
                pass
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
    deadline = time.monotonic() + 5
    while True:
        try:
            with output_lock(out):
                break
        except OutputExists:
            assert time.monotonic() < deadline
            time.sleep(0.05)


@pytest.mark.parametrize("how", ["signal received", "chained"])
def test_interrupt_inside_a_kernel_is_not_a_failed_run(tmp_path, how):
    """Ctrl-C inside a numba kernel surfaces as SystemError; the run is interrupted, not failed."""
    import signal

    from stabfit import _interrupt
    from stabfit._run_folder import empty_row

    folder = tmp_path / "run"
    row = empty_row("run", "film")

    def work(tmp, written):
        (Path(tmp) / "angles.csv").write_text("t_s,alpha_rad\n")
        written.append("angles.csv")
        if how == "chained":
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise SystemError("CPUDispatcher(<function _fit_spots>) returned a result "
                                  "with an exception set") from None  # fmt: skip
        _interrupt._STATE["signum"] = signal.SIGINT  # what the handler records
        raise SystemError("CPUDispatcher(<function _fit_spots>) returned NULL")

    with _interrupt.installed():
        with pytest.raises(_interrupt.Interrupted):
            build_run_folder(folder, {"id": 1}, row, False, work)
    assert not folder.exists() and sorted(p.name for p in tmp_path.iterdir()) == []
    assert row["status"] != "failed"


def test_a_signal_while_the_run_is_published_ends_it_as_published(tmp_path, monkeypatch):
    """SIGINT during the publishing rename: the run is complete, and the interruption says so.

    (Delivered when the rename's hold ended, it used to surface as a plain interruption: an
    interrupted `run --force` exited 130 with the new run already in place.)
    """
    import signal

    import stabfit._run_folder as run_folder
    from stabfit import _interrupt

    real = run_folder.replace_folder

    def publish_and_signal(tmp, outdir):
        real(tmp, outdir)
        os.kill(os.getpid(), signal.SIGINT)  # held back until the rename's block ends

    monkeypatch.setattr(run_folder, "replace_folder", publish_and_signal)
    folder = tmp_path / "run"
    with _interrupt.installed():
        with pytest.raises(_interrupt.Interrupted) as caught:
            _trivial_run(folder, {"id": 1})
        assert _interrupt.requested() == signal.SIGINT
    assert caught.value.published["status"] == "ok"
    assert (folder / "fit.json").read_text() == "{}\n" and (folder / "manifest.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_second_signal_while_an_interrupted_run_cleans_up_is_only_remembered(
    tmp_path, monkeypatch
):
    """A second SIGTERM while the first one unwinds the run (the process pool terminates its
    workers again when one of them exits) must not cut the cleanup short.

    (Seen once in the two-worker batch interrupt test: the run's temporary folder and lock
    file were left in OUTDIR.)
    """
    import shutil
    import signal

    import stabfit._run_folder as run_folder
    from stabfit import _interrupt
    from stabfit._run_folder import empty_row

    real = shutil.rmtree
    seconds = []

    def signalled_rmtree(path, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)  # the second signal, before the folder goes
        seconds.append(_interrupt.requested())
        real(path, *args, **kwargs)

    def work(tmp, written):
        (Path(tmp) / "fit.json").write_text("{}\n")
        written.append("fit.json")
        os.kill(os.getpid(), signal.SIGTERM)  # the first: raises in the run
        time.sleep(5.0)

    monkeypatch.setattr(run_folder.shutil, "rmtree", signalled_rmtree)
    folder = tmp_path / "run"
    with _interrupt.installed():
        with pytest.raises(_interrupt.Interrupted) as caught:
            build_run_folder(folder, {"id": 1}, empty_row("run", "film"), False, work)
    assert caught.value.signum == signal.SIGTERM
    assert seconds == [signal.SIGTERM]  # delivered, remembered, not raised
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no temporary folder, no lock


def test_a_worker_sigterm_inside_a_callback_prints_nothing_and_still_stops():
    """SIGTERM landing where Python cannot raise (a ``__del__``; llvmlite's ctypes callback
    while numba writes its cache) is not printed as "Exception ignored ... Traceback" by a
    campaign worker; it is delivered again and stops the task where the task can clean up."""
    import signal
    import subprocess
    import sys

    code = (
        "import os, signal, time\n"
        "from stabfit import _interrupt\n"
        "_interrupt.worker_init(os.getppid())\n"
        "class Finaliser:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "        time.sleep(0.5)\n"  # the handler raises here; Python swallows it
        "with _interrupt.in_task():\n"
        "    start = time.monotonic()\n"
        "    try:\n"
        "        del_me = Finaliser()\n"
        "        del del_me\n"
        "        while time.monotonic() - start < 10:\n"
        "            time.sleep(0.01)\n"
        "        print('not stopped')\n"
        "    except _interrupt.Interrupted as exc:\n"
        "        print('stopped', exc, _interrupt.requested(), flush=True)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stderr == ""
    assert out.stdout == f"stopped SIGTERM {signal.SIGTERM:d}\n"


def test_a_finalizer_failing_on_an_object_the_interruption_left_half_made_prints_nothing():
    """After Ctrl-C, an object whose ``__init__`` the interruption cut short can fail in its
    ``__del__`` (pyparsing's ``Forward`` while matplotlib was being imported): that echo is
    not printed as "Exception ignored ... Traceback"; before any interruption such a failure
    still is."""
    import subprocess
    import sys

    code = (
        "import gc, os, signal, sys, time\n"
        "from stabfit import _interrupt\n"
        "class HalfMade:\n"
        "    def __init__(self):\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "        time.sleep(1.0)\n"  # the handler raises here, before self.expr is set
        "        self.expr = 1\n"
        "    def __del__(self):\n"
        "        self.expr\n"
        "class Broken:\n"
        "    def __del__(self):\n"
        "        raise ValueError('a real finalizer bug')\n"
        "with _interrupt.installed():\n"
        "    Broken()\n"  # not interrupted yet: Python reports it
        "    sys.stderr.flush()\n"
        "    print('--', file=sys.stderr, flush=True)\n"
        "    try:\n"
        "        HalfMade()\n"
        "    except _interrupt.Interrupted:\n"
        "        gc.collect()\n"
        "        print('interrupted', flush=True)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    before, after = out.stderr.split("--\n")
    assert "ValueError: a real finalizer bug" in before
    assert after == ""
    assert out.stdout == "interrupted\n"


def test_a_signal_while_a_batch_starts_its_workers_stops_it_after_they_started(tmp_path):
    """SIGINT inside ``Process.start``, between a worker's launch and the parent's writing of
    its start-up data, would leave a child printing "EOFError: Ran out of input" with a
    traceback (seen in CI); it is remembered until the workers are started, then stops the
    batch, and nothing is printed."""
    import subprocess
    import sys

    code = (
        "import os, signal, sys\n"
        "import multiprocessing.util as util\n"
        "from stabfit import _executors, _interrupt\n"
        "real = util.spawnv_passfds\n"
        "def spawn(path, args, passfds):\n"
        "    pid = real(path, args, passfds)\n"
        "    if any(b'spawn_main' in os.fsencode(a) for a in args):\n"  # a worker, not a tracker
        "        os.kill(os.getpid(), signal.SIGINT)\n"  # it runs; its data is not sent yet
        "    return pid\n"
        "util.spawnv_passfds = spawn\n"
        "d = sys.argv[1]\n"
        "tasks = [(f'{d}/film_{i}', f'{d}/rig.toml', f'{d}/out_{i}', False, f'film_{i}', None)\n"
        "         for i in range(2)]\n"
        "with _interrupt.installed():\n"
        "    try:\n"
        "        _executors.run_local(tasks, 2, lambda task, row: print('row', row))\n"
        "    except _interrupt.Interrupted as exc:\n"
        "        print('interrupted', exc, flush=True)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert out.stdout == "interrupted SIGINT\n"
    assert "Traceback" not in out.stderr, out.stderr


def test_workers_are_born_with_sigint_blocked_even_when_the_resource_tracker_starts_then(
    tmp_path,
):
    """A Ctrl-C reaches every process of the group: a worker importing in its first second
    would print a KeyboardInterrupt traceback. Workers started in ``starting_workers`` are
    born with SIGINT blocked until their initializer ignores it, also in a fresh process
    whose first pool launches multiprocessing's resource tracker (which unblocks SIGINT and
    SIGTERM on its way out)."""
    import subprocess
    import sys

    code = (
        "import multiprocessing, signal\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from stabfit_common import ignore_interrupts, starting_workers\n"
        "def blocked():\n"
        "    return signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])\n"
        "def ignored():\n"
        "    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN and not blocked()\n"
        "if __name__ == '__main__':\n"
        "    ctx = multiprocessing.get_context('spawn')\n"
        "    with starting_workers():\n"
        "        pool = ProcessPoolExecutor(1, mp_context=ctx)\n"
        "        born = pool.submit(blocked)\n"
        "    print(born.result(), blocked())\n"
        "    pool.shutdown()\n"
        "    with starting_workers():\n"
        "        pool = ProcessPoolExecutor(1, mp_context=ctx, initializer=ignore_interrupts)\n"
        "        after = pool.submit(ignored)\n"
        "    print(after.result())\n"
        "    pool.shutdown()\n"
    )
    script = tmp_path / "pool.py"
    script.write_text(code)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["True", "False", "True"], out.stderr


def test_ctrl_c_while_a_two_worker_track_starts_its_workers_prints_one_line(tmp_path):
    """Ctrl-C (SIGINT to the whole process group) while ``stabfit track --workers 2`` starts
    its workers, the first one launched and importing: the workers leave it to the parent,
    which stops them and says so in one line; no traceback, no angles.csv."""
    import signal
    import subprocess
    import sys

    from test_pipeline import render_run

    film = render_run(tmp_path / "film", 0.2, 5)
    code = (
        "import os, signal, sys, time\n"
        "import multiprocessing.util as util\n"
        "from stabfit.cli import main\n"
        "real = util.spawnv_passfds\n"
        "def spawn(path, args, passfds):\n"
        "    pid = real(path, args, passfds)\n"
        "    if any(b'spawn_main' in os.fsencode(a) for a in args):\n"  # a worker
        "        time.sleep(0.3)\n"  # importing now; its start-up data not sent yet
        "        os.killpg(0, signal.SIGINT)\n"
        "    return pid\n"
        "util.spawnv_passfds = spawn\n"
        "sys.argv[0] = 'stabfit'\n"
        "main()\n"
    )
    out_csv = tmp_path / "angles.csv"
    args = ["track", film / "frames", "--rig", film / "rig.toml", "--workers", "2", "--quiet"]
    out = subprocess.run(
        [sys.executable, "-c", code, *map(str, args), "--out", str(out_csv)],
        capture_output=True,
        text=True,
        timeout=120,
        start_new_session=True,
    )
    assert out.returncode == 128 + signal.SIGINT, out.stderr
    assert out.stderr.splitlines() == [
        "stabfit track: interrupted (SIGINT); nothing was written"
    ], out.stderr
    assert not out_csv.exists()


def test_help_imports_no_numerical_package_and_version_answers():
    import subprocess
    import sys

    code = (
        "import sys\nfrom stabfit.cli import build_parser\nbuild_parser()\n"
        "heavy = ('numpy', 'scipy', 'cv2', 'numba', 'matplotlib', 'fitting', 'tracking', 'synth')\n"
        "print(','.join(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
    out = subprocess.run([sys.executable, "-m", "stabfit", "--version"], capture_output=True,
                         text=True)  # fmt: skip
    assert out.returncode == 0 and out.stdout.startswith("stabfit ")


@pytest.mark.parametrize(("command", "option"), [("fit", "--out"), ("run", "--out")])
def test_a_full_disk_names_the_output(tmp_path, capsys, monkeypatch, command, option):
    # a write that runs out of room raises OSError without a file name: the one line names
    # the command's output and what would fix it (it said only "[Errno 28] No space left")
    import errno
    import importlib

    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(importlib.import_module(f"stabfit._cmd_{command}"), "run", full)
    out = tmp_path / "out"
    argv = [command, str(tmp_path / "in.csv"), "--rig", str(tmp_path / "r.toml"), option, str(out)]
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        f"stabfit {command}: error: {out}: No space left on device while writing; free space "
        "there or write elsewhere\n"
    )


def test_an_unexpected_error_is_named_with_its_package():
    # OpenCV's exception class is called "error": a run's one line read "error: error: ..."
    import cv2

    from stabfit._run_folder import one_line

    assert one_line(cv2.error("bad kernel size")).startswith("cv2.error: ")
    assert one_line(ZeroDivisionError("division by zero")) == "ZeroDivisionError: division by zero"
