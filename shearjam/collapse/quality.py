"""Collapse quality: the smooth objective and the Houdayer-Hartmann S.

Smooth objective.  For each branch the master curve is modelled as a
polynomial of degree K in u (a Legendre series on the branch's own u range,
which changes only the conditioning, not the fitted curve), and its
coefficients are solved by weighted linear least squares for the current
parameters (variable projection).  The objective is

    chi2(theta) = sum_i ((v_i - P_branch(i)(u_i)) / sigma_i)^2,

a smooth function of the scaling parameters theta whenever the set of
points and their branches is fixed, so its curvature gives errors.

Houdayer-Hartmann S (J. Houdayer and A. K. Hartmann, PRB 70, 014418 (2004)):
for each point, the pairs of points of the *other* curves of its branch that
bracket it in u are fitted by a weighted straight line, giving a local master
value Y_i +- dY_i; S = mean_i (v_i - Y_i)^2 / (sigma_i^2 + dY_i^2) over the
points that have at least one bracketing pair.  S ~ 1 for a perfect collapse
within errors.  S is piecewise smooth with jumps where the bracketing
neighbours change, so it is reported, not optimised.
"""

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre


@dataclass
class BranchCurve:
    """The fitted master curve of one branch: a Legendre series on [lo, hi] in u."""

    lo: float
    hi: float
    coef: np.ndarray

    def __call__(self, u):
        return legendre.legval(self._t(u), self.coef)

    def basis(self, u, degree):
        """Legendre basis values P_0..P_degree at u (on this curve's range)."""
        return legendre.legvander(np.atleast_1d(self._t(u)), degree)[0]

    def _t(self, u):
        span = self.hi - self.lo if self.hi > self.lo else 1.0
        return 2.0 * (np.asarray(u, float) - self.lo) / span - 1.0


@dataclass
class MasterFit:
    """Result of the linear inner solve for fixed scaling parameters."""

    residuals: np.ndarray  # (v - P(u) - c Q(u)) / sigma, in the input order
    n_coef: int            # number of free linear coefficients
    curves: dict           # branch label -> BranchCurve of the scaling function P
    corrections: dict = None  # branch label -> BranchCurve of the correction Q (or None)

    @property
    def chi2(self):
        return float(self.residuals @ self.residuals)


def fit_master(u, v, sigma, branch, degree=4, meet=False, corr=None, corr_degree=0):
    """Weighted least-squares master curves, one per branch.

    Parameters
    ----------
    u, v, sigma : ndarray
        Collapse coordinates and the one-sigma error of v.
    branch : ndarray of int
        Branch label per point (0, 1).
    degree : int
        Polynomial degree per branch.
    meet : bool
        Demand that the two master curves take the same value at the upper
        end of their common u range (plastic flow: both branches meet at
        large X).  The correction terms are not constrained.
    corr : ndarray, optional
        Correction-to-scaling variable c_i (e.g. ``|dphi_i|^omega``): the model
        becomes v = P_branch(u) + c Q_branch(u), with Q a polynomial of
        degree ``corr_degree`` per branch, solved linearly like P.
    corr_degree : int
        Degree of Q.

    Returns
    -------
    MasterFit
    """
    w = 1.0 / sigma
    labels = list(np.unique(branch))
    blocks, columns, layout = [], 0, {}
    for b in labels:
        idx = np.flatnonzero(branch == b)
        lo, hi = float(u[idx].min()), float(u[idx].max())
        # the same map onto [-1, 1] as the BranchCurve that evaluates the result
        t = BranchCurve(lo, hi, None)._t(u[idx])
        parts = [legendre.legvander(t, degree)]
        if corr is not None:
            parts.append(legendre.legvander(t, corr_degree) * corr[idx, None])
        block = np.hstack(parts)
        layout[b] = (idx, lo, hi, columns, block.shape[1])
        blocks.append(block)
        columns += block.shape[1]
    A = np.zeros((len(u), columns))
    for b, block in zip(labels, blocks):
        idx, _, _, c0, nc = layout[b]
        A[idx, c0:c0 + nc] = block
    Aw, rhs = A * w[:, None], v * w
    constraint = None
    if meet and len(labels) == 2:
        (_, lo0, hi0, c0, _), (_, lo1, hi1, c1, _) = layout[labels[0]], layout[labels[1]]
        u_meet = min(hi0, hi1)
        constraint = np.zeros(columns)
        constraint[c0:c0 + degree + 1] = BranchCurve(lo0, hi0, None).basis(u_meet, degree)
        constraint[c1:c1 + degree + 1] -= BranchCurve(lo1, hi1, None).basis(u_meet, degree)
    if constraint is None:
        coef = np.linalg.lstsq(Aw, rhs, rcond=None)[0]
        n_coef = columns
    else:
        # eliminate the constant term of the second branch (its basis value is -1 in the constraint)
        j = layout[labels[1]][3]
        keep = np.arange(columns) != j
        reduced = Aw[:, keep] + np.outer(Aw[:, j], constraint[keep])
        sub = np.linalg.lstsq(reduced, rhs, rcond=None)[0]
        coef = np.empty(columns)
        coef[keep] = sub
        coef[j] = constraint[keep] @ sub
        n_coef = columns - 1
    residuals = rhs - Aw @ coef
    curves, corrections = {}, ({} if corr is not None else None)
    for b in labels:
        _, lo, hi, c0, _ = layout[b]
        curves[b] = BranchCurve(lo, hi, coef[c0:c0 + degree + 1])
        if corr is not None:
            corrections[b] = BranchCurve(lo, hi, coef[c0 + degree + 1:c0 + degree + 2 + corr_degree])
    return MasterFit(residuals, n_coef, curves, corrections)


def houdayer_hartmann(u, v, sigma, branch, curve):
    """Houdayer-Hartmann collapse quality S (see module docstring).

    Parameters
    ----------
    u, v, sigma : ndarray
        Collapse coordinates and one-sigma error of v.
    branch : ndarray of int
        Branch label; points are compared only within a branch.
    curve : ndarray
        Curve label (phi, or L); a point is never compared with its own curve.

    Returns
    -------
    S : float
        NaN when no point has a bracketing pair.
    n_used : int
        Number of points that entered S.
    """
    total, n_used = 0.0, 0
    for b in np.unique(branch):
        in_b = np.flatnonzero(branch == b)
        curves = {}
        for c in np.unique(curve[in_b]):
            idx = in_b[curve[in_b] == c]
            idx = idx[np.argsort(u[idx], kind="stable")]
            curves[c] = idx
        for c, idx in curves.items():
            ui = u[idx]
            # weighted sums over all bracketing neighbours from the other curves
            K = np.zeros(len(idx)); Kx = np.zeros(len(idx)); Ky = np.zeros(len(idx))
            Kxx = np.zeros(len(idx)); Kxy = np.zeros(len(idx))
            for c2, idx2 in curves.items():
                if c2 == c or len(idx2) < 2:
                    continue
                u2 = u[idx2]
                k = np.searchsorted(u2, ui, side="right") - 1
                ok = (k >= 0) & (k < len(u2) - 1)
                for nb in (k[ok], k[ok] + 1):
                    j = idx2[nb]
                    wj = 1.0 / sigma[j] ** 2
                    K[ok] += wj; Kx[ok] += wj * u[j]; Ky[ok] += wj * v[j]
                    Kxx[ok] += wj * u[j] ** 2; Kxy[ok] += wj * u[j] * v[j]
            delta = K * Kxx - Kx ** 2
            good = (K > 0) & (delta > 1e-12 * np.maximum(K * Kxx, 1e-300))
            if not good.any():
                continue
            x = ui[good]
            Y = (Kxx[good] * Ky[good] - Kx[good] * Kxy[good]
                 + x * (K[good] * Kxy[good] - Kx[good] * Ky[good])) / delta[good]
            dY2 = (Kxx[good] - 2.0 * x * Kx[good] + x ** 2 * K[good]) / delta[good]
            total += np.sum((v[idx][good] - Y) ** 2 / (sigma[idx][good] ** 2 + dY2))
            n_used += int(good.sum())
    return (total / n_used if n_used else float("nan")), n_used
