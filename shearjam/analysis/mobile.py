"""Mobile particles and their clusters over the contact network (the paper's Fig. 1).

A particle is mobile when its non-affine speed exceeds a threshold,
``|v_i - u(r_i)| > threshold * d0 * rate`` (paper: threshold 10, d0 = 1).
Clusters are the connected components of mobile particles over the contact
network (frame contacts, or overlaps found from radii).  Per frame: the
mobile fraction and the cluster sizes; the last steady frame is kept for the
snapshot figure (filled mobile, open immobile disks, shear arrows).
"""

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
from .base import Accumulator
from .convergence import ConvergenceMixin
from .uncertainty import series_error
from .contacts import find_contacts


def mobile_mask(velocities, rate, threshold=10.0, d0=1.0):
    """Boolean mask of mobile particles, ``|v_na| > threshold * d0 * rate``."""
    v = np.asarray(velocities, dtype=float)
    if not np.all(np.isfinite(v)):
        raise InputError("non-affine velocities are not finite (total velocities need rate= to be "
                         "made non-affine)")
    return np.hypot(v[:, 0], v[:, 1]) > threshold * d0 * rate


def cluster_labels(mask, contacts, n):
    """Labels of the clusters of ``mask`` particles linked by ``contacts`` (-1 for others)."""
    contacts = np.asarray(contacts, dtype=np.int64).reshape(-1, 2)
    both = mask[contacts[:, 0]] & mask[contacts[:, 1]] if contacts.size else np.zeros(0, bool)
    c = contacts[both]
    graph = coo_matrix((np.ones(c.shape[0]), (c[:, 0], c[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    labels = np.where(mask, labels, -1)
    # renumber mobile clusters 0..K-1
    _, dense = np.unique(labels[mask], return_inverse=True)
    out = np.full(n, -1, dtype=np.int64)
    out[mask] = dense
    return out


class MobileClusters(Accumulator):
    """Accumulator of mobile particles and their clusters.

    Parameters
    ----------
    rate : float
        Shear rate (1/t0); sets the threshold speed.
    threshold : float
        Mobile above ``threshold * d0 * rate`` (default 10).
    discard_strain : float
        Transient cut (default 1).
    """

    requires = frozenset({"velocities", "radii", "contacts"})
    record_kind = "mobile"

    def __init__(self, rate, *, threshold=10.0, discard_strain=1.0):
        if rate is None or not rate > 0:
            raise InputError("MobileClusters needs a positive rate")
        super().__init__(float(rate), discard_strain=discard_strain)
        self.threshold = float(threshold)
        self._fraction = []
        self._size_counts = None
        self._snapshot = None

    def _check_fields(self, frame):
        if frame.velocities is None:
            raise InputError("MobileClusters needs frame velocities "
                             "(a LAMMPS dump needs vx vy columns)")
        if frame.contacts is None and frame.radii is None:
            raise InputError("MobileClusters needs contacts or radii")

    def record_options(self, box):
        """The options of ``driver.record("mobile", ...)``: the threshold speed, d0/t0."""
        # as mobile_mask: threshold * d0 * rate; borrow: the last row's labels and positions are copied
        return {"speed": self.threshold * 1.0 * self.rate, "borrow": True}

    def _consume(self, frame, g):
        n = frame.n_particles
        mask = mobile_mask(frame.velocities, self.rate, self.threshold)
        contacts = frame.contacts
        if contacts is None:
            contacts = find_contacts(frame.positions, frame.radii, frame.box)
        labels = cluster_labels(mask, contacts, n)
        sizes = np.bincount(labels[labels >= 0]) if mask.any() else np.zeros(0, dtype=np.int64)
        self._add(mask.mean(), np.bincount(sizes, minlength=n + 1)[:n + 1])
        self._snapshot = dict(positions=frame.positions.copy(), box=frame.box, mobile=mask,
                              labels=labels, strain=g,
                              radii=None if frame.radii is None else frame.radii.copy())

    def _add(self, fraction, size_hist):
        self._fraction.append(fraction)
        # histogram of cluster sizes: fixed memory (N + 1 counts) however long the run
        if self._size_counts is None:
            self._size_counts = np.zeros(size_hist.shape[-1], dtype=np.int64)
        self._size_counts += size_hist

    def _consume_batch(self, batch, mask, g):
        rows = np.flatnonzero(mask)
        n = batch.labels.shape[1]
        self._fraction.extend((np.asarray(batch.count)[rows] / n).tolist())
        if self._size_counts is None:
            self._size_counts = np.zeros(batch.hist.shape[-1], dtype=np.int64)
        self._size_counts += np.asarray(batch.hist)[rows].sum(axis=0)      # integers: exact in any order
        last = rows[-1]
        labels = batch.labels[last].copy()
        lx, ly = batch.meta["box"]
        radii = batch.meta.get("radii")
        self._snapshot = dict(positions=batch.positions[last].copy(), box=(lx, ly, float(batch.tilt[last])),
                              mobile=labels >= 0, labels=labels, strain=g[last],
                              radii=None if radii is None else np.array(radii, dtype=float))

    def _record_scalars(self):
        """The mobile fraction with its error and independent samples, without the size table."""
        if not self._fraction:
            raise InputError("no steady-state frames accumulated")
        est = series_error(np.array(self._fraction))
        return {"mobile_fraction": est.mean, "mobile_fraction_err": est.err,
                "mobile_fraction_n_eff": est.n_eff}

    def result(self):
        """Return a :class:`MobileClustersResult`."""
        if not self._fraction:
            raise InputError("no steady-state frames accumulated")
        res = MobileClustersResult(np.array(self._fraction), self._size_counts, self._snapshot,
                                   rate=self.rate, threshold=self.threshold)
        return self._with_convergence(res)


class MobileClustersResult(ConvergenceMixin):
    """Mobile fraction, cluster sizes and the snapshot of the last frame.

    Attributes
    ----------
    mobile_fraction, mobile_fraction_err : float
        Mean fraction of mobile particles and its blocking error.
    mobile_fraction_stats : MeanError
        With effective independent samples, dof and the 95 % half-width.
    mean_cluster_size : float
        Particle-weighted mean cluster size ``sum s^2 / sum s`` (particles).
    sizes : pandas.DataFrame
        Cluster-size histogram: ``size``, ``count`` over all steady frames.
    """

    def __init__(self, fraction, size_counts, snapshot, *, rate, threshold):
        import pandas as pd
        self.fraction_series = fraction
        self.mobile_fraction_stats = series_error(fraction)
        self.mobile_fraction = self.mobile_fraction_stats.mean
        self.mobile_fraction_err = self.mobile_fraction_stats.err
        size = np.arange(size_counts.size)
        size_counts = size_counts.copy()
        size_counts[0] = 0
        total = float((size * size_counts).sum())
        self.mean_cluster_size = float((size ** 2 * size_counts).sum() / total) if total else 0.0
        present = size_counts > 0
        self.sizes = pd.DataFrame({"size": size[present], "count": size_counts[present]})
        self.snapshot = snapshot
        self.rate, self.threshold = rate, threshold

    def scalars(self):
        """Per-scene scalars: ``mobile_fraction`` (and its error, mean cluster size)."""
        est = self.mobile_fraction_stats
        return {"mobile_fraction": self.mobile_fraction,
                "mobile_fraction_err": self.mobile_fraction_err,
                "mobile_fraction_ci95": est.half_width(), "mobile_fraction_n_eff": est.n_eff,
                "mobile_fraction_n_blocks": float(est.n_blocks),
                "mean_cluster_size": self.mean_cluster_size}

    def to_frame(self):
        """The result's tidy table."""
        return self.sizes

    def to_dict(self):
        """Scalars and the cluster-size histogram."""
        return {**self.scalars(), "threshold": self.threshold, "n_frames_steady": len(self.fraction_series),
                "cluster_sizes": {k: v.tolist() for k, v in self.sizes.items()}}

    def plot(self, ax=None):
        """The paper's snapshot: filled mobile, open immobile disks, shear arrows."""
        from matplotlib.collections import PatchCollection
        from matplotlib.patches import Circle
        from ._plotting import axes
        ax = axes(ax)
        snap = self.snapshot
        lx, ly, xy = snap["box"]
        pos = snap["positions"].copy()
        pos[:, 1] = np.mod(pos[:, 1], ly)
        radii = snap["radii"] if snap["radii"] is not None else np.full(len(pos), 0.5)
        for filled in (False, True):
            sel = snap["mobile"] == filled
            patches = [Circle((x, y), r) for (x, y), r in zip(pos[sel], radii[sel])]
            ax.add_collection(PatchCollection(patches, facecolor="k" if filled else "none",
                                              edgecolor="k", linewidth=0.3))
        ax.plot([0, lx, lx + xy, xy, 0], [0, 0, ly, ly, 0], color="0.5", lw=0.6)
        for yy, sign in ((ly * 1.05, 1), (-ly * 0.05, -1)):
            ax.annotate("", xy=(lx / 2 + sign * lx / 4, yy), xytext=(lx / 2 - sign * lx / 4, yy),
                        arrowprops=dict(arrowstyle="->", lw=1.2))
        ax.set_aspect("equal")
        ax.set_xlim(min(0, xy) - 1, lx + max(0, xy) + 1)
        ax.set_ylim(-0.1 * ly, 1.1 * ly)
        ax.set_axis_off()
        return ax

    def __repr__(self):
        return (f"MobileClustersResult(mobile_fraction={self.mobile_fraction:.3g}, "
                f"mean_cluster_size={self.mean_cluster_size:.3g})")


def mobile_clusters(traj, *, rate, timestep=None, format=None, velocities=None, **options):
    """Mobile particles and clusters of a stored trajectory; ``**options`` go to :class:`MobileClusters`."""
    from .trajectory import accumulate
    acc = MobileClusters(rate, **options)
    accumulate(traj, acc, timestep=timestep, rate=rate, format=format,
               velocities=velocities)
    return acc.result()
