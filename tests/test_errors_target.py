"""--target-error: production stops at a checkpoint once every relative error reaches the target;
a resumed run stops at the same step."""

import pytest

from shearjam.errors import InputError
from shearjam.sweep import runner
from shearjam.sweep.runner import relative_errors, run_scene
from shearjam.sweep.scene import Scene

SCENE = dict(n=32, phi=0.86, rate=5e-2, warmup_strain=0.5, production_strain=40.0,
             observables=("stress",), relax_steps=500, seed=4, checkpoint_strain=1.0)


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
    saves = {"n": 0}
    real_save = runner.save_checkpoint

    def save_then_die(*args, **kwargs):
        real_save(*args, **kwargs)
        saves["n"] += 1
        if saves["n"] == 4:
            raise KeyboardInterrupt

    monkeypatch.setattr(runner, "save_checkpoint", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        run_scene(scene, tmp_path / "b", progress=False, target_error=target)
    monkeypatch.setattr(runner, "save_checkpoint", real_save)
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
