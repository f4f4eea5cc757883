"""stabfit batch --scheduler: the campaign of tests/test_pipeline.py through a real Dask
scheduler and two worker processes on 127.0.0.1 gives the local results."""

import math

import pytest
from test_pipeline import batch_once, make_campaign, read_summary, snapshot

from stabfit.cli import main

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "stabfit_campaign"


@pytest.fixture(scope="module")
def cluster():
    # real processes: a scheduler and two single-threaded workers listening on loopback
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        # None still starts the scheduler's HTTP server on 8787 (a busy port on a shared
        # machine: a warning, or a second cluster's retries); ":0" takes any free port
        dashboard_address=":0",
    ) as c:
        yield c


def same(a, b):
    """Cells equal: strings exactly, numbers to 1e-9 relative (identical arithmetic in other
    processes gives identical bits; the margin only guards against a BLAS reordering)."""
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    return math.isclose(x, y, rel_tol=1e-9, abs_tol=0.0)


@pytest.mark.slow  # ~35 s alone (it renders the campaign), ~15 s after tests/test_pipeline.py
def test_dask_gives_the_local_results(base, cluster, capsys):
    local, local_code, _ = batch_once(base, "local", ["--workers", "2"])
    campaign, rig = make_campaign(base)
    out = base / "dask"
    code = main(
        ["batch", str(campaign), "--rig", str(rig), "--out", str(out), "--scheduler",
         cluster.scheduler_address]
    )  # fmt: skip
    assert code == local_code == 3
    want, got = read_summary(local / "summary.csv"), read_summary(out / "summary.csv")
    assert list(got) == list(want)
    for run, row in want.items():
        for column, value in row.items():
            if column == "seconds":
                continue
            assert same(value, got[run][column]), (run, column, value, got[run][column])
    # the tracked angles are the same file
    for run in ("run_a", "run_b", "run_corrupt"):
        assert (out / run / "angles.csv").read_bytes() == (local / run / "angles.csv").read_bytes()
    # and a rerun through the scheduler skips every run and touches nothing
    before = snapshot(out)
    capsys.readouterr()
    main(
        ["batch", str(campaign), "--rig", str(rig), "--out", str(out), "--scheduler",
         cluster.scheduler_address]
    )  # fmt: skip
    assert "5 unchanged, skipped" in capsys.readouterr().out
    assert snapshot(out) == before


def test_unreachable_scheduler_is_one_line(base, tmp_path, capsys, monkeypatch):
    import stabfit._executors

    monkeypatch.setattr(stabfit._executors, "SCHEDULER_TIMEOUT", "2s")
    campaign, rig = make_campaign(base)
    code = main(
        ["batch", str(campaign), "--rig", str(rig), "--out", str(tmp_path / "o"), "--scheduler",
         "tcp://127.0.0.1:9"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "cannot connect" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing written
