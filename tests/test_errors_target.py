"""--target-error: production stops at a checkpoint once every relative error reaches the target;
a resumed run stops at the same step."""

import contextlib

import pytest

from shearjam.errors import InputError
from shearjam.sweep import runner
from shearjam.sweep.runner import relative_errors, run_scene
from shearjam.sweep.scene import Scene

SCENE = dict(n=32, phi=0.86, rate=5e-2, warmup_strain=0.5, production_strain=40.0,
             observables=("stress",), relax_steps=500, seed=4, checkpoint_strain=1.0)


@contextlib.contextmanager
def _interrupted_after_checkpoint(monkeypatch, n):
    """Within the block, a run is interrupted (KeyboardInterrupt) right after its n-th checkpoint."""
    saves = {"n": 0}
    real_save = runner.save_checkpoint

    def save_then_die(*args, **kwargs):
        real_save(*args, **kwargs)
        saves["n"] += 1
        if saves["n"] == n:
            raise KeyboardInterrupt

    monkeypatch.setattr(runner, "save_checkpoint", save_then_die)
    try:
        yield
    finally:
        monkeypatch.setattr(runner, "save_checkpoint", real_save)


def test_stops_at_the_target_and_resumed_equals_uninterrupted(tmp_path, monkeypatch):
    scene = Scene(**SCENE)
    target = 0.05
    first = run_scene(scene, tmp_path / "a", progress=False, target_error=target)
    prov, obs = first["provenance"], first["observables"]
    assert prov["target_reached"]
    assert prov["production_steps_done"] < scene.production_steps
    for name in ("pressure", "shear_stress"):
        assert obs[f"{name}_err"] / abs(obs[name]) <= target
    # stopped at the first checkpoint where the target held, not later
    assert prov["production_steps_done"] % scene.checkpoint_steps == 0

    # interrupt a second run after its 4th checkpoint, then resume it
    with _interrupted_after_checkpoint(monkeypatch, 4), pytest.raises(KeyboardInterrupt):
        run_scene(scene, tmp_path / "b", progress=False, target_error=target)
    second = run_scene(scene, tmp_path / "b", progress=False, target_error=target)
    assert second["provenance"]["resumed"]
    assert second["provenance"]["production_steps_done"] == prov["production_steps_done"]
    assert second["observables"] == obs


def test_bad_target_is_refused(tmp_path):
    with pytest.raises(InputError, match="target_error"):
        run_scene(Scene(**SCENE), tmp_path / "c", progress=False, target_error=-1)


def test_relative_errors_of_no_accumulators_is_empty():
    assert relative_errors({}) == {}


def test_progress_text_shows_each_error_and_the_projected_time_to_the_target():
    # 4 % after strain 10, at 3 wall seconds per strain: 2 % needs strain 40, 30 strain more = 90 s
    text = runner._errors_text({"pressure": 0.04, "xi": 0.01}, 0.02, 10.0, 3.0, 100.0)
    assert "pressure 4%" in text and "xi 1%" in text
    assert "strain ~40" in text and "~90 s" in text
    # beyond the production strain: the run ends there, in (30 - 10) * 3 s = 60 s
    text = runner._errors_text({"pressure": 0.04}, 0.02, 10.0, 3.0, 30.0)
    assert "beyond the production strain 30" in text and "~60 s" in text
    assert "~90 s at this pace" in text
    assert "reached" in runner._errors_text({"pressure": 0.01}, 0.02, 10.0, 3.0, 50.0)
    assert runner._duration(7200) == "2 h" and runner._duration(5) == "5 s"
    # no error yet (D/rate before its window is supported): shown as '-', no projection
    text = runner._errors_text({"D_over_rate": float("inf"), "pressure": 0.01}, 0.02, 1.0, 3.0, 50.0)
    assert "D_over_rate -" in text and "strain ~" not in text and "reached" not in text


def test_per_scalar_targets_stop_on_the_named_scalars_only(tmp_path):
    scene = Scene(**SCENE)
    res = run_scene(scene, tmp_path / "d", progress=False, target_error={"pressure": 0.05})
    prov, obs = res["provenance"], res["observables"]
    assert prov["target_reached"] and prov["target_error"] == {"pressure": 0.05}
    assert obs["pressure_err"] / abs(obs["pressure"]) <= 0.05
    # the same target for both scalars cannot stop earlier than for pressure alone
    both = run_scene(scene, tmp_path / "e", progress=False, target_error=0.05)
    assert both["provenance"]["production_steps_done"] >= prov["production_steps_done"]


@pytest.mark.parametrize("target, match", [({"xi": 0.05}, "'xi', not an error-carrying scalar"),
                                           ({"pressure": 0}, "pressure must be a positive"),
                                           ({"pressure": "x"}, "pressure must be a positive"),
                                           ({}, "names no scalar"), (float("nan"), "positive")])
def test_bad_per_scalar_targets_are_refused_in_one_line(tmp_path, target, match):
    with pytest.raises(InputError, match=match):
        run_scene(Scene(**SCENE), tmp_path / "f", progress=False, target_error=target)
    assert not (tmp_path / "f").exists()


def test_cli_parses_one_number_or_name_value_pairs():
    from shearjam.sweep.cli_run import parse_target_error
    assert parse_target_error("0.03") == 0.03
    assert parse_target_error("D_over_rate=0.03, pressure=0.01") == {"D_over_rate": 0.03, "pressure": 0.01}
    for bad, match in (("-1", "positive"), ("pressure=abc", "pressure must be"), ("=0.1", "NAME=REL"),
                       ("pressure=0.1,pressure=0.2", "twice"), ("pressure", "positive")):
        with pytest.raises(ValueError, match=match):
            parse_target_error(bad)


class _FakeResult:
    def __init__(self, rel_now, rows):
        import pandas as pd
        self._s = {"pressure": 1.0, "pressure_err": rel_now, "pressure_n_eff": 10.0}
        self.convergence = pd.DataFrame(
            [["pressure", g, 0.0, 1.0, r, r, 10.0] for g, r in rows], columns=runner_columns())

    def scalars(self):
        return self._s


class _FakeAcc:
    def __init__(self, res):
        self._res = res

    def result(self):
        return self._res


def runner_columns():
    from shearjam.analysis.convergence import COLUMNS
    return COLUMNS


def test_stop_needs_the_smoothed_error_too_not_one_low_estimate():
    # records on the law 0.1 / sqrt(strain), then a noisy low current error at strain 8 (0.02 < 0.025):
    # the fitted law there is ~0.027, above the target, so the run goes on
    rows = [(1.0, 0.1), (2.0, 0.0707), (4.0, 0.05), (8.0, 0.02)]
    status = runner.target_status({"stress": _FakeAcc(_FakeResult(0.02, rows))}, {"pressure": 0.025})
    assert status["rel_err"]["pressure"] == pytest.approx(0.02)
    assert 0.025 < status["smoothed"]["pressure"] < 0.0354
    assert not status["reached"]
    # on the law all along: 0.1 / sqrt(16) = 0.025 reaches it
    rows = [(1.0, 0.1), (2.0, 0.0707), (4.0, 0.05), (8.0, 0.0354), (16.0, 0.025)]
    assert runner.target_status({"stress": _FakeAcc(_FakeResult(0.025, rows))}, {"pressure": 0.0251})["reached"]
    # a targeted scalar with no result yet is not reached
    assert not runner.target_status({}, {"pressure": 0.5})["reached"]


def test_target_run_fixes_the_d_window_at_a_quarter_of_the_production_strain():
    scene = Scene(**dict(SCENE, observables=("msd",), production_strain=40.0, max_msd_strain=100.0))
    assert runner.msd_window_hi(scene) == 100.0
    assert runner.msd_window_hi(scene, {"D_over_rate": 0.05}) == 10.0
    assert runner.make_accumulators(scene, {"D_over_rate": 0.05})["msd"].window == (1.0, 10.0)
    assert runner.msd_window_hi(Scene(**dict(SCENE, observables=("msd",), max_msd_strain=3.0)), 0.1) == 3.0


def test_a_sweep_passes_its_target_table_to_every_scene(tmp_path):
    """A sweep file's [target_error] stops its scenes as run_scene(target_error=...) does."""
    from shearjam.sweep import Sweep, run_sweep

    toml = tmp_path / "sweep.toml"
    toml.write_text(
        "[scene]\nn = 32\nwarmup_strain = 0.5\nobservables = ['stress']\nrelax_steps = 500\n"
        "checkpoint_strain = 1.0\n"
        "[grid]\nphi = [0.86]\nrate = [5e-2]\nseed = [4]\n"
        "[production_strain]\ndefault = 40.0\n"
        "[target_error]\npressure = 0.05\nshear_stress = 0.05\n")
    sweep = Sweep.from_toml(str(toml))
    run_sweep(sweep, tmp_path / "out", workers=1, progress=False)
    scene = sweep.scenes()[0]
    import json
    result = json.loads((tmp_path / "out" / scene.name / "result.json").read_text())
    direct = run_scene(Scene(**SCENE), tmp_path / "direct", progress=False,
                       target_error={"pressure": 0.05, "shear_stress": 0.05})
    assert result["provenance"]["target_reached"]
    assert result["provenance"]["target_error"] == {"pressure": 0.05, "shear_stress": 0.05}
    assert result["provenance"]["production_steps_done"] < scene.production_steps
    assert result["provenance"]["production_steps_done"] == direct["provenance"]["production_steps_done"]


def test_a_pilot_pools_its_law_with_the_run_and_a_resumed_run_keeps_it(tmp_path, monkeypatch):
    from shearjam.analysis.convergence import pooled_amplitude
    scene = Scene(**SCENE)
    target = {"pressure": 0.05}
    run_scene(Scene(**dict(SCENE, seed=5, production_strain=8.0)), tmp_path / "pilot", progress=False)
    laws = runner.load_pilot(tmp_path / "pilot", scene, target)
    assert set(laws) == {"pressure"} and laws["pressure"]["dof"] > 1
    # several pilots pool: the same one twice keeps its law and doubles its degrees of freedom
    twice = runner.load_pilot([tmp_path / "pilot", str(tmp_path / "pilot")], scene, target)["pressure"]
    assert twice["amplitude"] == pytest.approx(laws["pressure"]["amplitude"])
    assert twice["dof"] == pytest.approx(2 * laws["pressure"]["dof"]) and twice["runs"] == 2
    res = run_scene(scene, tmp_path / "a", progress=False, target_error=target, pilot=tmp_path / "pilot")
    prov, obs = res["provenance"], res["observables"]
    assert prov["target_reached"] and prov["target_pilot"] == laws
    # the stop's quantity: the pilot's law pooled with the run's own error, at most the target
    import pandas as pd
    from shearjam.analysis.convergence import error_dof
    conv = pd.read_csv(tmp_path / "a" / "convergence.csv")
    g = float(conv[conv.observable == "pressure"].strain.iloc[-1])     # steady strain at the stop
    own = obs["pressure_err"] / abs(obs["pressure"]) * g ** 0.5
    pooled = pooled_amplitude(laws["pressure"]["amplitude"], laws["pressure"]["dof"], own,
                              error_dof(obs["pressure_err"], obs["pressure_ci95"])) / g ** 0.5
    assert prov["target_pooled_rel_err"]["pressure"] == pytest.approx(pooled, rel=1e-6)
    assert pooled <= 0.05
    # and the error the run reports at its stop is at most the target too
    assert obs["pressure_err"] / abs(obs["pressure"]) <= 0.05
    # interrupted after its 2nd checkpoint and resumed without naming the pilot: same stop
    with _interrupted_after_checkpoint(monkeypatch, 3), pytest.raises(KeyboardInterrupt):
        run_scene(scene, tmp_path / "b", progress=False, target_error=target, pilot=tmp_path / "pilot")
    again = run_scene(scene, tmp_path / "b", progress=False, target_error=target)
    assert again["provenance"]["production_steps_done"] == prov["production_steps_done"]


def test_a_bad_pilot_is_refused_in_one_line(tmp_path):
    scene = Scene(**SCENE)
    with pytest.raises(InputError, match="holds no finished scene"):
        run_scene(scene, tmp_path / "x", progress=False, target_error=0.05, pilot=tmp_path / "nothing")
    run_scene(Scene(**dict(SCENE, phi=0.84, production_strain=2.0)), tmp_path / "other", progress=False)
    with pytest.raises(InputError, match="another state point"):
        run_scene(scene, tmp_path / "y", progress=False, target_error=0.05, pilot=tmp_path / "other")
    with pytest.raises(InputError, match="only with target_error"):
        run_scene(scene, tmp_path / "z", progress=False, pilot=tmp_path / "other")


def test_cli_pilot_without_target_is_one_line_exit_2(tmp_path, capsys):
    from shearjam.cli import main
    rc = main(["run", "--n", "32", "--phi", "0.86", "--rate", "5e-2", "--production-strain", "2",
               "--observables", "stress", "--out", str(tmp_path / "r"), "--pilot", str(tmp_path / "p"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "only with target_error" in err and len(err.strip().splitlines()) == 1
