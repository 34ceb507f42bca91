"""Pair lists of soft disks in a sheared periodic cell (Python front end).

:func:`pair_list` finds every pair of disk images closer than
R_i + R_j + skin with a cell list (or by brute force over images in boxes
too small for one) and returns a :class:`PairList`; :func:`evaluate_contacts`
turns it into energy, forces, virial and contacts.  Used by the
:class:`~shearjam.simulate.SoftDisks` calculator, by the driver's frames and
by the stability estimate; the driver's fast path keeps its own Verlet list
inside :mod:`shearjam.simulate._kernels`.
"""

from dataclasses import dataclass

import numpy as np

from . import _kernels as K


@dataclass
class PairList:
    """Pair list of a configuration sorted by cell (see :mod:`._kernels`).

    Row a of ``pos`` is particle ``order[a]`` of the input; ``xy`` is the
    reduced tilt the images refer to.  Pair p is the image separation
    r_i - r_j + na Lx e_x + nb (xy, Ly) of rows i = ``i[p]``, j = ``j[p]``,
    its image (na, nb) coded in ``code[p]`` with the ranges |na| <= ka,
    |nb| <= kb (:func:`._kernels.image_code`); ``sr[p]`` is R_i + R_j.
    """

    pos: np.ndarray
    order: np.ndarray
    Lx: float
    Ly: float
    xy: float
    i: np.ndarray
    j: np.ndarray
    code: np.ndarray
    sr: np.ndarray
    ka: int = 1
    kb: int = 1

    @property
    def n_pairs(self):
        return int(self.i.shape[0])

    def shifts(self):
        """The flat table of image shifts of the kernels (:func:`._kernels.image_shifts`)."""
        shift = np.empty(2 * (2 * self.ka + 1) * (2 * self.kb + 1))
        K.image_shifts(int(self.ka), int(self.kb), float(self.Lx), float(self.Ly),
                       float(self.xy), shift)
        return shift

    def arrays(self):
        """Positional arguments ``pos, pi, pj, pcode, psr, npairs, shift`` of the kernels."""
        return (self.pos, self.i, self.j, self.code, self.sr, self.n_pairs, self.shifts())

    def separations(self):
        """d_ij of every pair, (M, 2)."""
        pos, i, j = self.pos, self.i, self.j
        shift = self.shifts().reshape(-1, 2)[self.code]
        return pos[i] - pos[j] + shift


def empty_pair_arrays(capacity):
    """Pair arrays (i, j, image code, R_i + R_j) of the given capacity (see ._kernels)."""
    capacity = int(capacity)
    return (np.empty(capacity, np.uint32), np.empty(capacity, np.uint32),
            np.empty(capacity, np.uint16), np.empty(capacity, np.float64))


def empty_band_starts():
    """The ``band_pairs`` array of a list (first pair of each band, see ._kernels)."""
    return np.zeros(K.MAX_BANDS + 1, np.int64)


#: Verlet skins (d0) of ``skin="auto"`` by number of disks: (largest n, skin).
#: Measured at phi = 0.84, rate 1e-4, dt 0.1 (docs/simulate.md, "Verlet skin by N"):
#: up to 8192 disks 0.2 and 0.4 cost the same (the list builds are ~0.6 ns of ~9
#: per particle-step), so the long-standing 0.2 is kept; at N = 1e6 the fastest
#: of the disks trips the criterion every ~20 steps and a build costs ~70 ns per
#: disk, and 0.4 was 7-12% cheaper than 0.2 in 3 of 4 rounds (0.5 no cheaper);
#: at 65536 0.3 was 2-7% cheaper than 0.2 and 0.4 (benchmarks/bench_skin.py; the
#: gains are near the noise of a shared machine).
AUTO_SKINS = ((32_768, 0.2), (262_144, 0.3))
AUTO_SKIN_LARGE = 0.4


def auto_skin(n):
    """Verlet skin, d0, that ``skin="auto"`` picks for n disks.

    A function of n alone, so a run and its resume (which stores the skin)
    use the same list; the forces do not depend on it (only the pair order
    of a list, i.e. round-off, and how often the list is rebuilt).

    Parameters
    ----------
    n : int
        Number of disks.

    Returns
    -------
    float
        The skin, in units of the small-disk diameter d0.
    """
    for largest, skin in AUTO_SKINS:
        if n <= largest:
            return skin
    return AUTO_SKIN_LARGE


def pair_capacity(n, skin):
    """A first guess of the pair-array size (grown on demand)."""
    return int(16 + n * (2.5 + 4.0 * skin))


def pair_list(positions, radii, Lx, Ly, xy, skin=0.0):
    """All pairs of disk images closer than R_i + R_j + skin.

    Parameters
    ----------
    positions : ndarray, shape (N, 2)
        Cartesian positions (any image), d0.
    radii : ndarray, shape (N,)
        Disk radii, d0.
    Lx, Ly : float
        Cell rows a = (Lx, 0) and b = (xy, Ly), d0.
    xy : float
        Tilt, d0 (any value: it is reduced to [-Lx/2, Lx/2)).
    skin : float
        Extra distance beyond contact, d0.
    """
    pos = np.array(positions, dtype=np.float64)[:, :2].copy()
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    n = pos.shape[0]
    Lx, Ly = float(Lx), float(Ly)
    xy = float(K.reduce_tilt(float(xy), Lx))
    K.wrap_positions(pos, Lx, Ly, xy)
    ncx, ncy = K.cell_grid(Lx, Ly, xy, 2.0 * float(radii.max()) + skin)
    cells = ncx >= 3 and ncy >= 3
    order = np.arange(n, dtype=np.int64)
    if cells:
        cell_start = np.empty(ncx * ncy + 1, np.int64)
        K.cell_sort(pos, Lx, Ly, xy, ncx, ncy, np.arange(n, dtype=np.int64), order, cell_start)
        pos = np.ascontiguousarray(pos[order])
        radii = np.ascontiguousarray(radii[order])
    cap = pair_capacity(n, skin)
    bands = empty_band_starts()
    while True:
        arrays = empty_pair_arrays(cap)
        if cells:
            m, _, ka, kb = K.build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin,
                                               *arrays, bands, np.zeros((0, 4), np.int64))
        else:
            m, _, ka, kb = K.build_pairs_brute(pos, radii, Lx, Ly, xy, skin, *arrays, bands)
        if m < cap:
            break
        cap = m + 1     # a list that fills its arrays may have lost its last pair (_scan)
    return PairList(pos, order, Lx, Ly, xy, *(a[:m] for a in arrays), ka, kb)


def evaluate_contacts(plist, k, alpha, contacts=True):
    """Energy, forces, virial and contacts of a pair list.

    Returns
    -------
    dict
        ``energy`` (k d0^2), ``forces`` (N, 2), ``virial`` (tau_xx, tau_yy,
        tau_xy) summed but not divided by the area, ``contact_numbers`` (N,),
        ``contacts`` (M, 2) with i < j, rows sorted (contacts of a disk with
        its own image are counted in ``contact_numbers`` but not listed);
        only with ``contacts=True``.
    """
    n = plist.pos.shape[0]
    forces = np.empty((n, 2))
    z = np.empty(n, np.int64)
    pairs = np.empty((plist.n_pairs if contacts else 0, 2), np.int64)
    energy, txx, tyy, txy, m = K.pair_observables(*plist.arrays(), float(k), float(alpha),
                                                   forces, z, pairs, contacts)
    order = plist.order
    out_forces = np.empty_like(forces)
    out_forces[order] = forces
    out_z = np.empty_like(z)
    out_z[order] = z
    result = {"energy": energy, "forces": out_forces, "virial": (txx, tyy, txy),
              "contact_numbers": out_z}
    if contacts:
        a, b = order[pairs[:m, 0]], order[pairs[:m, 1]]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        rank = np.argsort(lo * n + hi, kind="stable")          # canonical order
        result["contacts"] = np.column_stack([lo[rank], hi[rank]])
    return result


def largest_hessian_eigenvalue(plist, k, alpha, max_size=40_000):
    """Largest eigenvalue of the contact Hessian, k / d0^2 (0 without contacts).

    Lanczos (``scipy.sparse.linalg.eigsh``, largest algebraic) on Hessian-vector
    products, from a fixed start vector so the result is deterministic.  Deep
    overlaps give negative (tangential) eigenvalues; they do not limit the
    explicit-Euler step and are ignored.

    Above ``max_size`` disks only the principal sub-matrix of the stiffest
    region is used (the disks with the largest Gershgorin row sums and their
    neighbours two contacts deep).  By Cauchy interlacing its largest
    eigenvalue is a lower bound of the full one, so a dt it rejects is
    really unstable.
    """
    from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh
    from threadpoolctl import threadpool_limits

    n = plist.pos.shape[0]
    if n > max_size:
        plist = _stiffest_region(plist, k, alpha, max_size)
        n = plist.pos.shape[0]
    args = plist.arrays() + (float(k), float(alpha))
    out = np.empty((n, 2))

    def matvec(v):
        v = np.ascontiguousarray(np.asarray(v, dtype=np.float64).reshape(n, 2))
        K.hessian_times(*args, v, out)
        return out.reshape(-1).copy()

    if n < 4:
        h = np.column_stack([matvec(e) for e in np.eye(2 * n)])
        return max(float(np.linalg.eigvalsh(0.5 * (h + h.T))[-1]), 0.0)
    op = LinearOperator((2 * n, 2 * n), matvec=matvec, dtype=np.float64)
    v0 = np.random.default_rng(12345).standard_normal(2 * n)
    # ARPACK's vector operations on a second BLAS thread gain nothing here (the
    # matvec is ours), and OpenBLAS's idle threads spin afterwards: at N = 8192
    # one-thread runs used 9.5 ns of CPU per particle-step for 7.4 of wall, the
    # excess taken from whatever runs on the other core
    with threadpool_limits(limits=1, user_api="blas"):
        try:
            lam = eigsh(op, k=1, which="LA", v0=v0, tol=1e-4, maxiter=2000,
                        return_eigenvectors=False)[0]
        except ArpackNoConvergence as exc:
            lam = exc.eigenvalues[0] if len(exc.eigenvalues) else 0.0
    return max(float(lam), 0.0)


def _stiffest_region(plist, k, alpha, max_size):
    """Sub-list of the pairs among the stiffest disks and their neighbourhood."""
    n = plist.pos.shape[0]
    rowsum = np.empty(n)
    K.gershgorin(*plist.arrays(), float(k), float(alpha), rowsum)
    chosen = np.zeros(n, bool)
    chosen[np.argsort(rowsum)[-max(1, max_size // 40):]] = True
    i, j = plist.i, plist.j
    for _ in range(2):
        touch = chosen[i] | chosen[j]
        chosen[i[touch]] = True
        chosen[j[touch]] = True
    keep = chosen[i] & chosen[j]
    index = np.cumsum(chosen) - 1
    return PairList(plist.pos[chosen], plist.order[chosen], plist.Lx, plist.Ly, plist.xy,
                    index[i[keep]].astype(np.uint32), index[j[keep]].astype(np.uint32),
                    plist.code[keep], plist.sr[keep], plist.ka, plist.kb)


def coincident_pairs(plist):
    """Pairs (i, j) whose centres coincide (some image at distance exactly 0)."""
    d = plist.separations()
    same = (d[:, 0] == 0.0) & (d[:, 1] == 0.0)
    return np.sort(plist.order[np.column_stack([plist.i[same], plist.j[same]])], axis=1)


def gershgorin_bound(plist, k, alpha):
    """Cheap upper bound of the largest Hessian eigenvalue, k / d0^2 (inf if centres coincide).

    See :func:`shearjam.simulate._kernels.gershgorin`.
    """
    return float(K.gershgorin(*plist.arrays(), float(k), float(alpha),
                              np.empty(plist.pos.shape[0])))
