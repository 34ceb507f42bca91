"""Every collapse with phi_J fitted and held: fit_collapse_both, fit_joint_collapse_both, CLI --phi-j-held."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from shearjam.collapse import (CollapseInputError, fit_collapse, fit_collapse_both,
                               fit_joint_collapse_both, synthetic_table)


@pytest.fixture(scope="module")
def pressure():
    # known truth: phi_J = 0.8433, kappa = 1.1, mu = 3.5
    return synthetic_table("pressure", n_points=120, noise=0.02, seed=3)


def test_both_is_the_free_fit_and_the_held_fit(pressure):
    both = fit_collapse_both(pressure, "pressure", error_col="value_err", phi_J=0.8433, seed=0)
    free = fit_collapse(pressure, "pressure", error_col="value_err", seed=0)
    held = fit_collapse(pressure, "pressure", error_col="value_err", seed=0, fix={"phi_J": 0.8433})
    assert both.fitted.values == free.values and both.held.values == held.values
    assert both.held.values["phi_J"] == 0.8433 and not both.held.vary["phi_J"]
    assert both.fitted.vary["phi_J"] and abs(both.fitted.values["phi_J"] - 0.8433) < 3e-3
    # held at the truth, the exponents are the true ones within 3 errors
    for name, true in (("kappa", 1.1), ("mu", 3.5)):
        assert abs(both.held.values[name] - true) < 3 * both.held.stderr[name] + 1e-3, name
    frame = both.to_frame()
    assert set(frame.fit) == {"fitted", "held"} and len(frame) == 6
    assert frame.query("fit == 'held' and parameter == 'phi_J'").stderr.iloc[0] == 0.0
    text = both.report()
    assert "phi_J held at 0.8433" in text and "(held)" in text
    assert json.dumps(both.to_dict())


def test_held_off_the_truth_moves_the_exponents_and_fits_worse(pressure):
    both = fit_collapse_both(pressure, "pressure", error_col="value_err", phi_J=0.855, seed=0)
    assert both.held.quality["redchi"] > 2 * both.fitted.quality["redchi"]
    assert abs(both.held.values["kappa"] - both.fitted.values["kappa"]) > 3 * both.fitted.stderr["kappa"]


def test_joint_both_and_bad_input(pressure):
    small = synthetic_table("pressure", n_points=60, noise=0.02, seed=5)
    stress = synthetic_table("stress", n_points=60, noise=0.02, seed=4)
    both = fit_joint_collapse_both({"pressure": {"table": small, "error_col": "value_err"},
                                    "stress": {"table": stress, "error_col": "value_err"}},
                                   seed=0, maxiter=40, degree=4)
    assert both.held.values["phi_J"] == 0.8433
    assert set(both.fitted.values) == set(both.held.values)
    with pytest.raises(CollapseInputError, match="do not also fix it"):
        fit_collapse_both(pressure, "pressure", fix={"phi_J": 0.84})


def _run(*args):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "shearjam", "collapse", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=300)


def test_cli_phi_j_held(tmp_path):
    path = tmp_path / "p.csv"
    synthetic_table("pressure", n_points=60, noise=0.02, seed=5).to_csv(path, index=False)
    out = _run(path, "--observable", "pressure", "--error-col", "value_err", "--degree", "4",
               "--phi-j-held", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["phi_J_held"]["phi_J"] == {"value": 0.8433, "stderr": 0.0}
    assert result["phi_J"]["stderr"] > 0
    assert np.isfinite(result["phi_J_held"]["kappa"]["stderr"])
    assert "[[Side by side]]" in out.stdout
    bad = _run(path, "--observable", "pressure", "--phi-j-held", "0.84", "--fix", "phi_J=0.84")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "drop --fix phi_J" in bad.stderr
