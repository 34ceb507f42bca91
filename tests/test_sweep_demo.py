"""`shearjam demo --quick`: the main job end to end (sweep, fits, every figure), as a subprocess."""

import json
import os
import subprocess
import sys

FIGURES = ["snapshots.png", "msd.png", "diffusion.png", "correlation.png", "xi.png",
           "flow_curves.png", "flow_collapse.png"]


def test_demo_quick(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "shearjam", "demo", "--quick", "--out", str(out),
                           "--no-progress"], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in FIGURES:
        data = (out / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    summary = json.loads((out / "fits.json").read_text())
    # every collapse was attempted: it is either fitted or its failure is reported
    assert set(summary["fits"]) | set(summary["fit_errors"]) >= {"diffusion", "length", "pressure", "stress"}
    assert summary["n_scenes"] == 18
    # the flow-curve collapses are well posed even on the tiny grid
    for obs in ("pressure", "stress"):
        params = summary["fits"][obs]["params"]
        assert 0.80 < params["phi_J"]["value"] < 0.88
        assert params["phi_J"]["stderr"] > 0
    # every collapse twice: phi_J fitted and held at the paper's 0.8433
    for obs in ("pressure", "stress"):
        held = summary["fits"][f"{obs} | phi_J held"]["params"]["phi_J"]
        assert held == {"value": 0.8433, "stderr": 0.0, "vary": False}
    # the summary prints only the pinned fits; one line names the rest
    assert set(summary["pinned"]) == {k for k, f in summary["fits"].items() if f["valid"]}
    assert set(summary["left_out"]) == {k for k, f in summary["fits"].items() if not f["valid"]}
    table_lines = proc.stdout.split("-----\n", 1)[1].split("left out", 1)[0].splitlines()
    printed = [line for line in table_lines if " = " in line]
    assert len(printed) == len(summary["pinned"]) > 0
    left = [line for line in proc.stdout.splitlines() if line.startswith("left out")]
    others = list(summary["left_out"]) + list(summary["fit_errors"])
    assert len(left) == (1 if others else 0)
    assert all(k in left[0] for k in others)
    # D/rate against xi: overall and per regime, with and without the xi cut
    assert len(summary["D_vs_xi_by_regime"]) == 8 and (out / "diffusion_vs_xi.csv").exists()
    assert summary["xi_cut"]["floor_d0"] == 1.5 and summary["xi_cut"]["box_fraction_of_L"] == 0.25
    # the printed report puts ours beside the paper's
    assert "paper" in proc.stdout and "0.8433" in proc.stdout
    assert "slope s =" in proc.stdout
    # the slope against the rate at phi_J, for each observable, or the reason it is missing
    missing = {k.replace("rate exponent ", "") for k in summary["fit_errors"] if k.startswith("rate exponent")}
    assert set(summary["rate_exponents"]) | missing == {"D/rate", "xi", "p", "sigma"}
    assert "Rate exponents at phi_J = 0.8433" in proc.stdout
    for res in summary["rate_exponents"].values():
        assert res["slope_err"] > 0 and res["expected"] is not None
    assert (out / "summary.txt").read_text().strip() in proc.stdout.strip()
    table = (out / "sweep" / "results.csv").read_text().splitlines()
    assert len(table) == 1 + 18


def test_reanalysis_reproduces_a_fresh_run(tmp_path):
    """Re-deriving D/rate and xi from a scene's stored series gives what its run computed."""
    from shearjam.sweep import Scene
    from shearjam.sweep.folder import load_result
    from shearjam.sweep.reanalyse import RECOMPUTED, reanalyse_sweep
    from shearjam.sweep.runner import run_scene
    scene = Scene(n=64, phi=0.86, rate=5e-2, warmup_strain=0.5, production_strain=9.0,
                  observables=("msd", "corr"), corr_interval=0.05, checkpoint_strain=9.0,
                  relax_steps=2000)
    folder = tmp_path / "sweep" / scene.name
    run = run_scene(scene, folder, progress=False)["observables"]
    assert run["xi"] > 0 and run["D_over_rate"] > 0
    changes = reanalyse_sweep(tmp_path / "sweep", revision="test")
    assert changes.empty, changes.to_string()          # nothing differs from the run
    again = load_result(folder)                         # rewritten file still verifies
    for key in RECOMPUTED:
        assert again["observables"][key] == run[key], key
    prov = again["provenance"]
    assert prov["analysis_revision"] == "test"
    assert set(prov["reanalysed"]) == set(RECOMPUTED)
    assert "D_over_rate_err" in prov["kept_from_run"] and "xi_err" in prov["kept_from_run"]
    # a series edited after the run changes the recomputed value (the rule is really applied)
    corr = (folder / "corr.csv").read_text().splitlines()
    last = corr[-1].split(",")
    corr[-1] = ",".join(last[:2] + ["-10.0", "0.001"])   # the deepest, significant minimum at L/2
    (folder / "corr.csv").write_text("\n".join(corr) + "\n")
    changes = reanalyse_sweep(tmp_path / "sweep", revision="test", write=False)
    after = dict(zip(changes.scalar, changes.after))
    assert after["xi"] == float(last[0]) and after["xi_at_half_box"] is True


def test_sweep_target_error_table_plans_per_observable(tmp_path, capsys):
    """[target_error] per scalar: validated, and --estimate --pilot plans each scene from its own targets."""
    import numpy as np
    import pandas as pd
    import pytest
    from shearjam.cli import main
    from shearjam.errors import InputError
    from shearjam.sweep.sweep import Sweep
    head = ('[scene]\nn = 32\nwarmup_strain = 1.0\nobservables = ["msd", "stress"]\n'
            '[grid]\nphi = [0.80, 0.86]\nrate = [1e-2]\nseed = [1]\n[production_strain]\ndefault = 50.0\n')
    toml = tmp_path / "sweep.toml"
    toml.write_text(head + "[target_error]\nD_over_rate = 0.03\npressure = 0.01\n")
    sweep = Sweep.from_toml(toml)
    assert sweep.target_error == {"D_over_rate": 0.03, "pressure": 0.01}
    for bad, message in (("xi = 0.05", "'xi' is not an error-carrying scalar"),
                         ("pressure = -1", "positive relative error"), ("pressure = true", "positive")):
        (tmp_path / "bad.toml").write_text(head + "[target_error]\n" + bad + "\n")
        with pytest.raises(InputError, match=message):
            Sweep.from_toml(tmp_path / "bad.toml")
    # pilot: rel_err = A / sqrt(strain) with A = 0.3 (D/rate) and 0.05 (pressure), 10 s per strain
    g = 2.0 ** np.arange(0, 4)
    conv = pd.concat([pd.DataFrame({"observable": name, "strain": g, "wall_s": 10.0 * g, "estimate": 1.0,
                                    "err": a / np.sqrt(g), "rel_err": a / np.sqrt(g), "n_eff": g})
                      for name, a in (("D_over_rate", 0.3), ("pressure", 0.05), ("shear_stress", 9.0))])
    scene = sweep.scenes()[0]
    (tmp_path / "pilot" / scene.name).mkdir(parents=True)
    conv.to_csv(tmp_path / "pilot" / scene.name / "convergence.csv", index=False)
    assert main(["sweep", str(toml), "--out", str(tmp_path / "o"), "--estimate", "--pilot",
                 str(tmp_path / "pilot")]) == 0
    out = capsys.readouterr().out
    # D/rate needs (0.3/0.03)^2 = 100, pressure (0.05/0.01)^2 = 25; shear_stress has no target
    row = next(line for line in out.splitlines() if line.strip().startswith(scene.name))
    assert " D_over_rate " in row and "100" in row
    # 100 strains at 10 s = 0.278 h needed; planned: capped at 50, plus warm-up 1: 51 x 10 s = 0.142 h
    assert "0.278 core-hours of production" in out and "0.142 core-hours" in out


def test_committed_campaign_sweep_files_are_the_issue_13_plan():
    """The campaign's sweep files parse, and carry the grid and targets the plan (data/README.md) states."""
    import glob
    from shearjam.sweep.sweep import Sweep
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
    targets = {"D_over_rate": 0.03, "xi": 0.05, "pressure": 0.01, "shear_stress": 0.01}
    paper = Sweep.from_toml(os.path.join(root, "paper_size_sweep.toml"))
    assert paper.base["n"] == 8192 and paper.base["warmup_strain"] == 1.0 and paper.seeds == [1]
    assert paper.phi == [0.80, 0.82, 0.83, 0.835, 0.84, 0.845, 0.85, 0.86, 0.88, 0.90]
    assert paper.rate == [1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5]
    slow = Sweep.from_toml(os.path.join(root, "paper_size_slow_sweep.toml"))
    assert slow.phi == [0.90] and slow.rate == [3e-6, 1e-6] and slow.base["n"] == 8192
    sizes = []
    for path in sorted(glob.glob(os.path.join(root, "finite_size_sweep_N*.toml"))):
        fs = Sweep.from_toml(path)
        assert fs.phi == [0.80, 0.84, 0.88] and fs.rate == [1e-4, 1e-5] and fs.seeds == [1, 2]
        sizes.append(fs.base["n"])
        assert fs.target_error == targets
    assert sorted(sizes) == [1024, 2048, 4096, 8192, 16384]
    # the N = 8192 finite-size scenes are the paper-size scenes (copied, then skipped by the sweep)
    fs8 = {s.name: s for s in Sweep.from_toml(os.path.join(root, "finite_size_sweep_N8192.toml")).scenes()}
    for scene in paper.scenes():
        if scene.name in fs8:
            assert fs8[scene.name] == scene
    hertz = Sweep.from_toml(os.path.join(root, "hertz_sweep.toml"))
    ref = Sweep.from_toml(os.path.join(root, "reference_sweep.toml"))
    assert hertz.base["alpha"] == 2.5 and (hertz.phi, hertz.rate) == (ref.phi, ref.rate)
    for sweep in (paper, slow, hertz):
        assert sweep.target_error == targets


def test_xi_cut_regimes_and_slopes_on_known_relations():
    """Per-regime slopes recover the power laws a synthetic table was built with; the cut drops what it says."""
    import numpy as np
    import pandas as pd
    from shearjam.sweep.figures import assign_regime, diffusion_xi_slopes, xi_cut
    rows = []
    for phi in (0.80, 0.82, 0.86, 0.88):
        for k, rate in enumerate(np.logspace(-5, -1.5, 8)):
            rows.append({"phi": phi, "rate": rate, "xi": 2.0 + 0.7 * k + 10 * (phi - 0.8), "L": 32.0})
    t = pd.DataFrame(rows)
    regime = assign_regime(t)
    # plastic iff rate >= 1e4 |phi - 0.8433|^4
    np.testing.assert_array_equal(regime == "plastic", t.rate >= 1e4 * np.abs(t.phi - 0.8433) ** 4)
    assert set(regime[t.phi < 0.8433]) <= {"plastic", "quasi-static below"}
    # known relations: D/rate = 0.03 xi in plastic flow, 0.01 xi^2 when quasi-static; 1 % errors
    slope = np.where(regime == "plastic", 1.0, 2.0)
    pref = np.where(regime == "plastic", 0.03, 0.01)
    t["D_over_rate"] = pref * t.xi ** slope
    t["D_over_rate_err"], t["xi_err"] = 0.01 * t.D_over_rate, 0.01 * t.xi
    t.loc[0, "xi"], t.loc[1, "xi"] = 1.2, 9.0      # one below the floor, one above L/4 = 8
    assert list(xi_cut(t)[:2]) == ["floor", "box"] and (xi_cut(t)[2:] == "").all()
    s = diffusion_xi_slopes(t).set_index(["regime", "points"])
    assert abs(s.loc[("plastic", "xi cut"), "slope"] - 1.0) < 1e-6
    for side in ("quasi-static below", "quasi-static above"):
        assert s.loc[(side, "xi cut"), "n_points"] >= 3, side
        assert abs(s.loc[(side, "xi cut"), "slope"] - 2.0) < 1e-6, side
    assert s.loc[("all", "xi cut"), "n_points"] == len(t) - 2
