"""Plain-data checkpoints (shearjam._state): every accumulator and the driver survive a
round trip through JSON + npz bit for bit, and nothing but allow-listed classes is rebuilt."""

import json
import math
import pickle

import numpy as np
import pandas as pd
import pytest

from shearjam import _state
from shearjam.sweep.runner import _SERIES, _checkpoint_classes, _initial_state, make_accumulators
from shearjam.sweep.scene import Scene

SCENE = Scene(n=32, phi=0.86, rate=5e-2, warmup_strain=0.2, production_strain=6.0,
              observables=("msd", "corr", "stress", "mobile"), relax_steps=300, seed=4)


@pytest.fixture(scope="module")
def frames():
    """Frames of a short real run, with every field the four accumulators need."""
    from shearjam.simulate import OverdampedShear
    driver = OverdampedShear.from_state_dict(_initial_state(SCENE)["driver"])
    accs = make_accumulators(SCENE)
    requires = frozenset().union(*(frozenset(getattr(a, "requires", ())) for a in accs.values()))
    out = []
    driver.attach(lambda: out.append(driver.frame(requires)), interval=10)
    driver.run(SCENE.production_steps)
    return out


def _round_trip(obj, tmp_path, classes):
    path = tmp_path / "state.npz"
    _state.save(path, obj, classes)
    back, _ = _state.load(path, classes)
    return back


def _equal(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.mark.parametrize("name", ["msd", "corr", "stress", "mobile"])
def test_accumulator_resumed_from_state_file_is_bit_identical(name, frames, tmp_path):
    classes = _checkpoint_classes(SCENE)
    whole = make_accumulators(SCENE)[name]
    for frame in frames:
        whole.update(frame)
    part = make_accumulators(SCENE)[name]
    half = len(frames) // 2
    for frame in frames[:half]:
        part.update(frame)
    part = _round_trip(part, tmp_path, classes)
    assert type(part) is type(whole)
    for frame in frames[half:]:
        part.update(frame)
    a, b = whole.result(), part.result()
    pd.testing.assert_frame_equal(_SERIES[name](a), _SERIES[name](b), check_exact=True)
    sa, sb = a.scalars(), b.scalars()
    assert sa.keys() == sb.keys() and all(_equal(sa[k], sb[k]) for k in sa), (sa, sb)


def test_driver_state_round_trip_continues_bit_for_bit(tmp_path):
    from shearjam.simulate import OverdampedShear
    state = _initial_state(SCENE)
    a = OverdampedShear.from_state_dict(state["driver"])
    a.run(200)
    b = OverdampedShear.from_state_dict(_round_trip(a.state_dict(), tmp_path, ()))
    a.run(300)
    b.run(300)
    assert np.array_equal(a.atoms.positions, b.atoms.positions)
    assert a.strain == b.strain and a.nsteps == b.nsteps


class Holder:
    pass


def test_shared_references_cycles_and_types_survive(tmp_path):
    arr = np.arange(6.0).reshape(2, 3)
    h = Holder()
    h.same = [arr, arr]
    h.me = h
    h.misc = {1: (np.float64(0.1), np.int32(-3), np.bool_(True)), "s": frozenset({"a"}),
              "x": float("nan"), "y": -math.inf, "big": 2 ** 100, "rng": np.random.default_rng(5)}
    back = _round_trip(h, tmp_path, {Holder})
    assert back.me is back and back.same[0] is back.same[1]
    assert np.array_equal(back.same[0], arr) and back.same[0].dtype == arr.dtype
    t = back.misc[1]
    assert type(t[0]) is np.float64 and t[0] == 0.1 and type(t[1]) is np.int32 and t[1] == -3
    assert type(t[2]) is np.bool_ and t[2]
    assert math.isnan(back.misc["x"]) and back.misc["y"] == -math.inf and back.misc["big"] == 2 ** 100
    assert back.misc["rng"].random() == np.random.default_rng(5).random()


def test_class_outside_the_allow_list_is_refused_both_ways(tmp_path):
    with pytest.raises(TypeError, match="Holder cannot be stored"):
        _state.save(tmp_path / "s.npz", {"h": Holder()}, classes=())
    _state.save(tmp_path / "s.npz", {"h": Holder()}, classes={Holder})
    with pytest.raises(_state.StateFileError, match="not in the allow-list"):
        _state.load(tmp_path / "s.npz", classes=())


def test_object_arrays_and_pickles_are_refused(tmp_path):
    with pytest.raises(TypeError, match="Python objects"):
        _state.save(tmp_path / "s.npz", np.array([None, 1], dtype=object), classes=())
    # an npz holding an object array (a pickle inside) is not loaded
    np.savez(tmp_path / "o.npz", __tree__=np.frombuffer(b"{}", np.uint8), a0=np.array([{}], dtype=object))
    with pytest.raises(_state.StateFileError, match="not a readable"):
        _state.load(tmp_path / "o.npz", classes=())
    (tmp_path / "p.npz").write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(_state.StateFileError, match="pickle"):
        _state.load(tmp_path / "p.npz", classes=())


def test_altered_content_fails_the_checksum(tmp_path):
    path = tmp_path / "s.npz"
    _state.save(path, {"a": np.zeros(4), "n": 3}, classes=())
    # rewrite the file with one array element changed but everything else kept (a valid npz)
    with np.load(path) as npz:
        members = {k: npz[k] for k in npz.files}
    members["a0"] = members["a0"].copy()
    members["a0"][2] = 1e-300
    np.savez(path, **members)
    with pytest.raises(_state.StateFileError, match="checksum"):
        _state.load(path, classes=())
    tree = json.loads(members["__tree__"].tobytes())
    tree["tree"]["items"][1][1] = 4
    members["a0"][2] = 0.0
    members["__tree__"] = np.frombuffer(json.dumps(tree).encode(), np.uint8)
    np.savez(path, **members)
    with pytest.raises(_state.StateFileError, match="checksum"):
        _state.load(path, classes=())
