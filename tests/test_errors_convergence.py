"""Convergence records: rows at doubling strains, errors falling as 1/sqrt(strain), plot, pickling."""

import pickle

import numpy as np
from scipy.signal import lfilter

from shearjam.analysis import FlowCurve, TransverseMSD
from shearjam.analysis.convergence import COLUMNS
from shearjam.frame import Frame


def _flow_curve(n, seed=0, a=0.9, dg=0.01):
    rng = np.random.default_rng(seed)
    x = lfilter([1.0], [1.0, -a], rng.normal(size=n))
    acc = FlowCurve(discard_strain=0.0)
    pos = np.zeros((1, 2))
    for k in range(n):
        acc.update(Frame(positions=pos, box=(1.0, 1.0, 0.0), strain=dg * k, time=float(k),
                         pressure=1.0 + 0.01 * x[k], shear_stress=0.2 + 0.01 * x[k]))
    return acc


def test_records_at_doubling_strains_with_errors_falling_as_inverse_root_strain():
    res = _flow_curve(3200, dg=0.08).result()   # steady strain 256
    conv = res.convergence
    assert list(conv.columns) == COLUMNS
    assert set(conv.observable) == {"pressure", "shear_stress"}
    p = conv[conv.observable == "pressure"]
    # the first frame at or past each doubling strain (frames every 0.08)
    np.testing.assert_allclose(p.strain.to_numpy()[:-1], 0.5 * 2.0 ** np.arange(len(p) - 1), atol=0.08)
    assert p.strain.iloc[-1] == np.float64(3199 * 0.08)
    # the last row is the result itself
    assert p.estimate.iloc[-1] == res.pressure and p.err.iloc[-1] == res.pressure_err
    assert np.all(np.diff(p.wall_s) >= 0) and np.all(np.diff(p.n_eff.iloc[3:]) > -0.5 * p.n_eff.iloc[3:-1])
    late = p[p.strain >= 4]
    slope = np.polyfit(np.log(late.strain), np.log(late.err), 1)[0]
    assert -0.7 < slope < -0.3, slope


def _walks(T, N=64, sd=0.2, dg=0.05, seed=0):
    y = np.cumsum(np.random.default_rng(seed).normal(0, sd, size=(T, N)), axis=0)
    acc = TransverseMSD(rate=1.0, discard_strain=1.0, window=(1.0, 3.0))
    for k in range(T):
        acc.update(Frame(positions=np.zeros((N, 2)), box=(1e9, 1e9, 0.0), time=k * dg,
                         nonaffine_displacement=np.column_stack([np.zeros(N), y[k]])))
    return acc


def test_msd_convergence_and_pickled_log():
    acc = _walks(2600)
    acc2 = pickle.loads(pickle.dumps(acc))
    conv = acc.result().convergence
    d = conv[conv.observable == "D_over_rate"].dropna(subset=["err"])
    assert d.strain.iloc[0] >= 8 and d.strain.iloc[-1] > 120      # D/rate has an error once lags fit
    ratio = d.err.iloc[0] / d.err.iloc[-1]
    expected = np.sqrt(d.strain.iloc[-1] / d.strain.iloc[0])
    assert 0.6 * expected < ratio < 1.5 * expected, (ratio, expected)
    assert acc2.result().convergence[["strain", "estimate", "err"]].equals(conv[["strain", "estimate", "err"]])


def test_plot_convergence_draws_both_panels():
    res = _flow_curve(400).result()
    ax1, ax2 = res.plot_convergence()
    assert ax1.get_xscale() == "log" and ax2.get_xlabel() == "wall seconds"
    assert len(ax1.lines) == 4          # two observables, each with its 1/sqrt(strain) guide
