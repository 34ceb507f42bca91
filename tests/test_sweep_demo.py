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
    # the printed report puts ours beside the paper's
    assert "paper" in proc.stdout and "0.8433" in proc.stdout
    assert "slope s =" in proc.stdout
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
