"""fit.json carries the named correlation matrix of every unknown and its provenance."""

import json

import numpy as np
import pytest

import fitting
from conftest import PHYSICS_RIG_TOML, TABLE1, noisy_record, reference_motion

NOISE = np.radians(0.03)
IC_KEYS = ("alpha_rad", "alpha_dot_rad_s", "beta_rad", "beta_dot_rad_s")


@pytest.fixture(scope="module")
def two_record_fit():
    t = np.arange(500) / 250.0
    large = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))
    small = reference_motion(TABLE1, t, np.radians([14.0, 0.0, -12.0, 0.0]))
    records = [
        noisy_record(t, large, NOISE, 11, "run_a"),
        noisy_record(t, small, NOISE, 12, "run_b"),
    ]
    # the first record loses three frames, as a tracked film would (rows with empty angles)
    a = records[0]
    alpha, beta = a.alpha.copy(), a.beta.copy()
    alpha[[40, 41, 300]] = np.nan
    beta[[40, 41, 300]] = np.nan
    records[0] = fitting.record_from_arrays(a.t, alpha, beta, name="run_a")
    result = fitting.fit(records, fitting.default_rig())
    assert result.success, result.message
    return records, result


def test_correlation_matrix_is_named_symmetric_unit_diagonal_and_matches(two_record_fit):
    records, result = two_record_fit
    # through the JSON text, as a reader of the file gets it
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    names = d["correlation"]["names"]
    rho = np.array(d["correlation"]["matrix"], dtype=float)
    expected = [f"K{i}" for i in range(1, 11)] + [
        f"{r}.{k}" for r in ("run_a", "run_b") for k in IC_KEYS
    ]
    assert names == expected
    assert list(d["parameters"]) == names[:10]
    assert rho.shape == (len(names), len(names))
    assert np.array_equal(rho, rho.T)
    assert np.array_equal(np.diag(rho), np.ones(len(names)))
    assert np.all(np.abs(rho) <= 1.0 + 1e-12)
    # the file's matrix is result.correlation up to the symmetrisation of rounding (~1e-16)
    np.testing.assert_allclose(rho, result.correlation, rtol=0, atol=1e-12)
    # and it is the covariance normalised by the reported 1-sigma bounds
    std = np.concatenate([result.std, result.initial_conditions_std.ravel()])
    np.testing.assert_allclose(rho * np.outer(std, std), result.covariance, rtol=1e-9, atol=0)


def test_provenance_names_version_records_sources_rig_and_flagged_frames(two_record_fit):
    records, result = two_record_fit
    block = fitting.provenance(records, sources=["a/angles.csv", "b/angles.csv"], rig="rig.toml")
    d = result.to_dict(provenance=block)["provenance"]
    assert d["records"] == ["run_a", "run_b"]
    assert d["flagged_frames"] == {"run_a": 3, "run_b": 0}
    assert d["sources"] == ["a/angles.csv", "b/angles.csv"] and d["rig"] == "rig.toml"
    assert d["stabfit_version"] == fitting.provenance()["stabfit_version"] != ""
    assert d["created_utc"].endswith("Z") and len(d["created_utc"]) == 20
    # without a block, the fit still says which version made it and from which records
    bare = result.to_dict()["provenance"]
    assert bare["records"] == ["run_a", "run_b"] and bare["stabfit_version"]


@pytest.mark.slow
def test_reported_correlation_matches_observed_scatter(table1_truth):
    """Over seeded repeats the correlation of two estimates is the reported one."""
    t, X = table1_truth
    rig = fitting.default_rig()
    n = 40
    estimates, reported = [], []
    for seed in range(n):
        result = fitting.fit(noisy_record(t, X, NOISE, 1000 + seed), rig)
        assert result.success, result.message
        i, j = result.names.index("K3"), result.names.index("K4")
        estimates.append(result.values[[i, j]])
        reported.append(result.correlation[i, j])
    observed = np.corrcoef(np.array(estimates).T)[0, 1]
    rho = float(np.mean(reported))
    # the stiffness and its delta^2 term trade off strongly on one release, so the check has
    # teeth; a sample correlation of n draws scatters by (1 - rho^2) / sqrt(n) (Fisher), and
    # 4 of those (plus the spread of the reported values) is the tolerance
    tolerance = 4 * (1 - rho**2) / np.sqrt(n) + np.std(reported)
    assert abs(rho) > 0.5
    assert observed == pytest.approx(rho, abs=tolerance)


def test_diagnose_names_records_by_their_folders_and_writes_provenance(tmp_path, capsys):
    """Two runs' angles.csv (as stabfit run writes them) keep their run names everywhere."""
    from stabfit.cli import main

    t = np.arange(500) / 250.0
    paths = []
    for name, x0, seed in (
        ("run3", [26.0, 0.0, 24.0, 0.0], 31),
        ("run4", [15.0, 0.0, -13.0, 0.0], 32),
    ):
        X = reference_motion(TABLE1, t, np.radians(x0))
        folder = tmp_path / name
        folder.mkdir()
        path = folder / "angles.csv"
        path.write_text(fitting.record_csv(noisy_record(t, X, NOISE, seed)), encoding="utf-8")
        paths.append(str(path))
    rig = tmp_path / "rig.toml"
    rig.write_text(PHYSICS_RIG_TOML, encoding="utf-8")
    out = tmp_path / "diagnosis.json"
    assert main(["diagnose", *paths, "--rig", str(rig), "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert list(d["baseline"]["initial_conditions"]) == ["run3", "run4"]
    assert d["provenance"]["records"] == ["run3", "run4"]
    assert d["provenance"]["sources"] == paths and d["provenance"]["rig"] == str(rig)
    assert d["baseline"]["provenance"] == d["provenance"]
    names = d["baseline"]["correlation"]["names"]
    assert "run3.alpha_rad" in names and "run4.beta_dot_rad_s" in names
    assert "angles_1" not in capsys.readouterr().out
