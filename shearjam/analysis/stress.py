"""Flow curves: pressure and shear stress time series with their block-averaged errors.

Each steady-state frame contributes ``p`` and ``sigma`` (paper, Eq. A1):
taken from the frame when it carries them (our driver), otherwise computed
from positions and radii by :func:`~shearjam.analysis.contacts.virial_stress`
for the harmonic contact law (say ``stress="frame"`` to refuse that and
require the fields).  Means come with the error of the automated blocking
method (:func:`~shearjam.analysis.uncertainty.series_error`), which accounts
for the time correlation of the series, with its effective number of
independent samples and a Student-t 95 % interval.  Units: k (2D: force per length).
"""

import numpy as np

from ..errors import InputError
from .base import Accumulator
from .convergence import ConvergenceMixin
from .uncertainty import series_error
from .contacts import virial_stress


class FlowCurve(Accumulator):
    """Accumulator of the pressure and shear stress series of one scene.

    Parameters
    ----------
    rate, discard_strain :
        Strain axis and transient cut (default: first strain of 1 discarded).
    stress : {"auto", "frame", "virial"}
        Where the stresses come from (see module notes).
    stiffness : float
        Contact stiffness k for the virial, default 1.

    Notes
    -----
    On our driver the stresses can be summed inside the compiled loop
    (``record_kind = "stress"``): ``update_batch()`` takes those batches
    and gives the same series as ``update()`` on the frames.
    """

    #: What the default ``stress="auto"`` reads (``"virial"``: radii and contacts instead).
    requires = frozenset({"pressure", "shear_stress"})
    record_kind = "stress"

    def __init__(self, *, rate=None, discard_strain=1.0, stress="auto", stiffness=1.0):
        if stress not in ("auto", "frame", "virial"):
            raise InputError("stress must be 'auto', 'frame' or 'virial'")
        super().__init__(rate, discard_strain=discard_strain)
        self.stress = stress
        self.stiffness = float(stiffness)
        self.requires = (frozenset({"radii", "contacts"}) if stress == "virial"
                         else frozenset({"pressure", "shear_stress"}))
        self.record_kind = None if stress == "virial" else "stress"
        # (strain, time, p, sigma) per steady frame: tuples from update(), (k, 4) arrays from
        # update_batch(); _table() joins them into one array (a record needs them all)
        self._rows = []

    def record_options(self, box):
        """The driver's stress records: lent (the rows are copied here) in large batches (4 numbers a sample)."""
        return {"borrow": True, "batch": 1024}

    def _check_fields(self, frame):
        has_stress = frame.pressure is not None and frame.shear_stress is not None
        if self.stress == "frame" and not has_stress:
            raise InputError("frames carry no pressure/shear_stress (stress='frame' was asked)")
        if (self.stress == "virial" or not has_stress) and frame.radii is None:
            raise InputError("frames carry neither pressure/shear_stress nor radii: cannot compute "
                             "the virial (add a radius column or give stresses)")

    def _consume(self, frame, g):
        if self.stress != "virial" and frame.pressure is not None and frame.shear_stress is not None:
            p, s = float(frame.pressure), float(frame.shear_stress)
        else:
            p, s = virial_stress(frame.positions, frame.radii, frame.box, frame.contacts,
                                 self.stiffness)
        self._rows.append((g, frame.time, p, s))

    def _consume_batch(self, batch, mask, g):
        cols = (g[mask], np.asarray(batch.time, float)[mask], np.asarray(batch.pressure, float)[mask],
                np.asarray(batch.shear_stress, float)[mask])
        self._rows.append(np.column_stack(cols))

    def _table(self):
        """All rows as one (n, 4) array; ``self._rows`` is left holding just that array."""
        if not self._rows:
            raise InputError("no steady-state frames accumulated")
        if len(self._rows) > 1 or not isinstance(self._rows[0], np.ndarray):
            parts, run = [], []
            for r in self._rows:            # runs of tuples (frames) become arrays, in order
                if isinstance(r, np.ndarray):
                    if run:
                        parts.append(np.array(run, dtype=float).reshape(-1, 4))
                        run = []
                    parts.append(r)
                else:
                    run.append(r)
            if run:
                parts.append(np.array(run, dtype=float).reshape(-1, 4))
            self._rows = [np.concatenate(parts)]
        return self._rows[0]

    def _record_scalars(self):
        """p and sigma with their errors and independent samples, without the result's table."""
        rows = self._table()
        out = {}
        for name, col in (("pressure", 2), ("shear_stress", 3)):
            est = series_error(rows[:, col])
            out.update({name: est.mean, f"{name}_err": est.err, f"{name}_n_eff": est.n_eff})
        return out

    def result(self):
        """Return a :class:`FlowCurveResult`."""
        rows = self._table()
        import pandas as pd
        table = pd.DataFrame(rows, columns=["strain", "time", "pressure", "shear_stress"])
        return self._with_convergence(FlowCurveResult(table, rate=self.rate))


class FlowCurveResult(ConvergenceMixin):
    """Pressure and shear stress of one scene: series, means, errors.

    Attributes
    ----------
    series : pandas.DataFrame
        Columns ``strain``, ``time`` (t0), ``pressure``, ``shear_stress`` (k).
    pressure, pressure_err, shear_stress, shear_stress_err : float
        Means and blocking errors.
    pressure_n_independent, shear_stress_n_independent : float
        Effective numbers of independent samples, ``variance / err**2``.
    pressure_ci95, shear_stress_ci95 : float
        Half-widths of the 95 % Student-t intervals.
    pressure_stats, shear_stress_stats : MeanError
        Everything above plus degrees of freedom and blocks.
    """

    def __init__(self, series, rate=None):
        self.series = series
        self.rate = rate
        for name in ("pressure", "shear_stress"):
            est = series_error(series[name].to_numpy(float))
            setattr(self, f"{name}_stats", est)
            setattr(self, name, est.mean)
            setattr(self, f"{name}_err", est.err)
            setattr(self, f"{name}_n_independent", est.n_eff)
            setattr(self, f"{name}_ci95", est.half_width())

    def scalars(self):
        """Per-scene scalars: p and sigma with errors, 95 % half-widths, independent samples, blocks."""
        out = {}
        for name in ("pressure", "shear_stress"):
            est = getattr(self, f"{name}_stats")
            out.update({name: est.mean, f"{name}_err": est.err, f"{name}_ci95": est.half_width(),
                        f"{name}_n_eff": est.n_eff, f"{name}_n_blocks": float(est.n_blocks)})
        return out

    def to_frame(self):
        """The result's tidy table."""
        return self.series

    def to_dict(self):
        """Scalars plus the number of frames and effective independent samples."""
        return {**self.scalars(), "n_frames_steady": int(len(self.series)),
                "pressure_n_independent": self.pressure_n_independent,
                "shear_stress_n_independent": self.shear_stress_n_independent}

    def plot(self, ax=None):
        """Time series of p and sigma versus strain, means as lines."""
        from ._plotting import axes
        ax = axes(ax)
        t = self.series
        for name, mean in (("pressure", self.pressure), ("shear_stress", self.shear_stress)):
            line, = ax.plot(t["strain"], t[name], lw=0.8, label=name.replace("_", " "))
            ax.axhline(mean, color=line.get_color(), ls="--", lw=0.8)
        ax.set_xlabel(r"$\gamma$")
        ax.set_ylabel(r"stress [$k$]")
        ax.legend()
        return ax

    def __repr__(self):
        return (f"FlowCurveResult(pressure={self.pressure:.4g} +/- {self.pressure_err:.2g}, "
                f"shear_stress={self.shear_stress:.4g} +/- {self.shear_stress_err:.2g})")


def flow_curve(traj, *, rate=None, timestep=None, format=None, **options):
    """Pressure and shear stress of a stored trajectory; ``**options`` go to :class:`FlowCurve`."""
    from .trajectory import accumulate
    acc = FlowCurve(rate=rate, **options)
    accumulate(traj, acc, timestep=timestep, rate=rate, format=format)
    return acc.result()
