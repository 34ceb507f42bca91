"""benchmarks/error_report.py --quick regenerates an errors.md with every section and its figure."""

import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "benchmarks"))

import error_report  # noqa: E402


def test_quick_report_writes_every_section(tmp_path, capsys):
    error_report.main(["--quick", "--out", str(tmp_path)])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    text = (tmp_path / "errors.md").read_text()
    for heading in ("## 1. Per-run calibration", "## 2. Seed-to-seed scatter", "## 3. Systematic error against the time step",
                    "## 4. D/rate against the upper end", "## 5. Convergence record",
                    "## 6. Runs that stop at a target error", "## Known limits"):
        assert heading in text, heading
    assert (tmp_path / "errors" / "convergence.png").stat().st_size > 1000
    assert summary["quick"] and set(summary["dt_extrapolation"]) >= {"pressure", "shear_stress"}
    # the simulator check (calibrate_on_simulator.py --quick) pooled a ratio per observable
    assert set(summary["simulator_pooled_ratio"]) >= {"pressure", "shear_stress"}
    # the pressure of a stable run is finite and the dt -> 0 value is near the measured ones
    p0 = summary["dt_extrapolation"]["pressure"]["dt0"]
    assert 0 < p0 < 1


def test_quick_report_writes_the_32_seed_section_from_stored_runs(tmp_path, capsys):
    import calibrate_on_simulator
    store, sim = tmp_path / "store", tmp_path / "sim.json"
    calibrate_on_simulator.main(["--quick", "--seeds", "4", "--groups", "2", "--store", str(store), "--out", str(sim)])
    first = json.loads(sim.read_text())
    # stored runs are analysed again, not run again: the same values, in no time
    again = tmp_path / "again.json"
    calibrate_on_simulator.main(["--quick", "--seeds", "4", "--groups", "2", "--store", str(store), "--analyse-only",
                                 "--out", str(again)])
    assert json.loads(again.read_text())["rows"] == first["rows"] and len(first["group_rows"]) == 2 * len(first["rows"])
    capsys.readouterr()
    error_report.main(["--quick", "--out", str(tmp_path), "--seeds32", str(sim), "--seeds32-before", str(again),
                       "--seeds32-xi-soft", str(again)])
    text = (tmp_path / "errors.md").read_text()
    assert "### 2e. 4 seeds per row" in text and "group_ratios_before" in text and "soft_ratio" in text
