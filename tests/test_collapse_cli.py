"""``shearjam collapse`` end to end, in a subprocess (exit codes, JSON, plot, bad tables)."""

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from shearjam.collapse import synthetic_table


def _run(*args):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "shearjam", "collapse", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    path = tmp_path_factory.mktemp("collapse") / "flow.csv"
    df = synthetic_table("pressure", n_points=130, noise=0.02, seed=41)
    df = df.rename(columns={"value": "pressure", "value_err": "pressure_err"})
    # an extra rate the paper leaves out: must be dropped by --rate-max
    extra = df.groupby("phi").head(1).copy()
    extra["rate"], extra["pressure"] = 0.1, extra["pressure"] * 50
    df = pd.concat([df, extra], ignore_index=True)
    df.to_csv(path, index=False)
    return path, df


def test_json_last_line_and_plot(table, tmp_path):
    path, df = table
    png = tmp_path / "collapse.png"
    out = _run(path, "--observable", "pressure", "--rate-max", 0.05, "--seed", 3, "--bootstrap", 20,
               "--plot", png, "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    for name in ("phi_J", "kappa", "mu"):
        assert set(result[name]) >= {"value", "stderr"} and result[name]["stderr"] > 0
        assert result[name]["stderr_bootstrap"] > 0
    assert result["n_points"] == 130  # the rate-0.1 rows are outside the window
    assert 0.5 < result["quality"]["redchi"] < 1.6
    for name, truth in (("phi_J", 0.8433), ("kappa", 1.1), ("mu", 3.5)):
        assert abs(result[name]["value"] - truth) < 2.5 * result[name]["stderr"]
    assert "[[Variables]]" in out.stdout and "error 'pressure_err'" in out.stdout
    assert png.stat().st_size > 10_000
    assert not [p for p in os.listdir(tmp_path) if p != "collapse.png"]  # no temporary left over


def test_fix_gives_phi_J_only(table):
    path, _ = table
    out = _run(path, "--observable", "pressure", "--rate-max", 0.05, "--fix", "kappa=1.1", "mu=3.5",
               "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["kappa"] == {"value": 1.1, "stderr": 0.0}
    assert abs(result["phi_J"]["value"] - 0.8433) < 1e-3


@pytest.mark.parametrize("edit,message", [
    ("missing", "no value column (tried 'value', 'pressure')"),
    ("nan", "NaN"),
    ("negative", "non-positive"),
    ("one_branch", "need at least 4 distinct phi"),
    ("few_points", "point(s)"),
])
def test_bad_tables_exit_2_with_one_line(table, tmp_path, edit, message):
    _, df = table
    df = df.copy()
    if edit == "missing":
        df = df.drop(columns="pressure")
    elif edit == "nan":
        df.loc[5, "pressure"] = np.nan
    elif edit == "negative":
        df.loc[5, "pressure"] = -1.0
    elif edit == "one_branch":
        df = df[df.phi > 0.86]
    elif edit == "few_points":
        df = df[df.rate < 5e-7]
    bad = tmp_path / f"{edit}.csv"
    df.to_csv(bad, index=False)
    extra = ["--degree", "6"] if edit == "few_points" else []
    out = _run(bad, "--observable", "pressure", *extra)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert message in lines[0]


def test_bad_arguments_exit_2(table, tmp_path):
    path, _ = table
    out = _run(path, "--observable", "pressure", "--fix", "kappa")
    assert out.returncode == 2 and "NAME=VALUE" in out.stderr
    out = _run(tmp_path / "nope.csv", "--observable", "pressure")
    assert out.returncode == 2 and "no such file" in out.stderr
    out = _run(path, "--observable", "viscosity")
    assert out.returncode == 2
