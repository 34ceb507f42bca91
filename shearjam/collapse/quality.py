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

    def _t(self, u):
        span = self.hi - self.lo if self.hi > self.lo else 1.0
        return 2.0 * (np.asarray(u, float) - self.lo) / span - 1.0


@dataclass
class MasterFit:
    """Result of the linear inner solve for fixed scaling parameters."""

    residuals: np.ndarray  # (v - P(u)) / sigma, in the input order
    n_coef: int            # number of free linear coefficients
    curves: dict           # branch label -> BranchCurve

    @property
    def chi2(self):
        return float(self.residuals @ self.residuals)


def _design(u, degree):
    lo, hi = float(u.min()), float(u.max())
    span = hi - lo if hi > lo else 1.0
    return legendre.legvander(2.0 * (u - lo) / span - 1.0, degree), lo, hi


def fit_master(u, v, sigma, branch, degree=4, meet=False):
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
        Demand that the two branches take the same value at the upper end of
        their common u range (plastic flow: both branches meet at large X).

    Returns
    -------
    MasterFit
    """
    w = 1.0 / sigma
    labels = np.unique(branch)
    designs = {}
    for b in labels:
        idx = np.flatnonzero(branch == b)
        V, lo, hi = _design(u[idx], degree)
        designs[b] = (idx, V, lo, hi)
    residuals = np.empty(len(u))
    curves = {}
    if meet and len(labels) == 2:
        (i0, V0, lo0, hi0), (i1, V1, lo1, hi1) = designs[labels[0]], designs[labels[1]]
        u_meet = min(hi0, hi1)
        p0 = BranchCurve(lo0, hi0, np.zeros(degree + 1))
        p1 = BranchCurve(lo1, hi1, np.zeros(degree + 1))
        e0 = legendre.legvander(np.atleast_1d(p0._t(u_meet)), degree)[0]
        e1 = legendre.legvander(np.atleast_1d(p1._t(u_meet)), degree)[0]
        # eliminate c1[0] (P_0 = 1): c1[0] = e0 . c0 - e1[1:] . c1[1:]
        n0, n1 = len(i0), len(i1)
        A = np.zeros((n0 + n1, 2 * degree + 1))
        A[:n0, : degree + 1] = V0 * w[i0, None]
        A[n0:, : degree + 1] = np.outer(w[i1], e0)
        A[n0:, degree + 1:] = (V1[:, 1:] - e1[None, 1:]) * w[i1, None]
        rhs = np.concatenate([v[i0] * w[i0], v[i1] * w[i1]])
        sol = np.linalg.lstsq(A, rhs, rcond=None)[0]
        c0, c1r = sol[: degree + 1], sol[degree + 1:]
        c1 = np.concatenate([[e0 @ c0 - e1[1:] @ c1r], c1r])
        res = rhs - A @ sol
        residuals[i0], residuals[i1] = res[:n0], res[n0:]
        p0.coef, p1.coef = c0, c1
        curves = {labels[0]: p0, labels[1]: p1}
        return MasterFit(residuals, 2 * degree + 1, curves)
    for b, (idx, V, lo, hi) in designs.items():
        Vw = V * w[idx, None]
        coef = np.linalg.lstsq(Vw, v[idx] * w[idx], rcond=None)[0]
        residuals[idx] = (v[idx] - V @ coef) * w[idx]
        curves[b] = BranchCurve(lo, hi, coef)
    return MasterFit(residuals, len(labels) * (degree + 1), curves)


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
