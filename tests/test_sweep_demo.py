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
