"""The :class:`SoftDisks` ASE calculator: power-law repulsive contacts of disks."""

import math

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from ..errors import InputError
from ..system import check_finite_positions, get_box, get_radii, stress_from_virial
from .pairs import evaluate_contacts, pair_list


def check_contact_law(k, alpha):
    """Validate (k, alpha); returns them as floats."""
    k = float(k)
    alpha = float(alpha)
    if not (k > 0.0 and math.isfinite(k)):
        raise InputError(f"contact stiffness k must be positive and finite, got {k}")
    if not (alpha >= 2.0 and math.isfinite(alpha)):
        raise InputError(
            f"contact exponent alpha must be >= 2 (2: harmonic, 2.5: Hertzian), got {alpha}; "
            "for alpha < 2 the contact stiffness diverges at first contact and explicit "
            "Euler has no stable time step")
    return k, alpha


class SoftDisks(Calculator):
    r"""Soft frictionless disks with power-law repulsion, in a 2D sheared cell.

    Two disks i, j with radii R_i, R_j at separation d_ij = r_i - r_j (the
    nearest image, or every image that touches in tiny boxes) overlap by
    delta = R_i + R_j - ``|d_ij|``.  While delta > 0 they repel with

    .. math::  f_{ij} = k\, \delta^{\alpha-1}\, \hat d_{ij},
               \qquad U = \frac{k}{\alpha} \delta^\alpha ,

    alpha = 2 harmonic (U = k delta^2 / 2), 2.5 Hertzian.  Radii come from
    :func:`shearjam.system.get_radii` (species table or per-atom ``'radius'``
    array); the cell must follow :func:`shearjam.system.get_box` (rows
    a = (Lx, 0, 0), b = (xy, Ly, 0), c = (0, 0, Lz), any tilt); z is ignored.

    Units: lengths d0, energies k d0^2 (alpha = 2), forces k d0, stress k
    (force per length: with Lz = 1 ASE's "volume" is the area Lx Ly).

    Stress convention.  The virial of the paper is
    tau_ab = (1/(Lx Ly)) sum_{pairs} f_ij,a d_ij,b, with p = (tau_xx + tau_yy)/2
    and sigma = -tau_xy (both positive for repulsive contacts under positive
    shear rate).  ASE's stress is the derivative of the energy with respect to
    strain per volume (tension positive), s = -tau, hence

        p = -(s_xx + s_yy) / 2 ,     sigma = s_xy .

    Use :meth:`get_pressure` and :meth:`get_shear_stress` rather than doing
    this by hand.

    Parameters
    ----------
    k : float
        Contact stiffness (the unit of stress), default 1.
    alpha : float
        Exponent of the overlap energy, >= 2; default 2 (harmonic).

    Examples
    --------
    >>> from shearjam import random_packing, SoftDisks
    >>> atoms = random_packing(64, 0.9, seed=0)
    >>> atoms.calc = SoftDisks()
    >>> bool(atoms.calc.get_pressure(atoms) > 0)
    True
    """

    implemented_properties = ["energy", "free_energy", "forces", "stress", "contact_numbers"]
    default_parameters = {"k": 1.0, "alpha": 2.0}
    nolabel = True

    def __init__(self, k=1.0, alpha=2.0, **kwargs):
        k, alpha = check_contact_law(k, alpha)
        super().__init__(k=k, alpha=alpha, **kwargs)
        self._radii = None
        self._contacts = None

    @property
    def k(self):
        """Contact stiffness k."""
        return float(self.parameters["k"])

    @property
    def alpha(self):
        """Exponent alpha of the overlap energy."""
        return float(self.parameters["alpha"])

    def set(self, **kwargs):
        if "k" in kwargs or "alpha" in kwargs:
            check_contact_law(kwargs.get("k", self.parameters.get("k", 1.0)),
                              kwargs.get("alpha", self.parameters.get("alpha", 2.0)))
        return super().set(**kwargs)

    def check_state(self, atoms, tol=1e-15):
        # ASE compares positions, numbers, cell, pbc... but not radii
        changes = super().check_state(atoms, tol=tol)
        if self._radii is not None and "radius" not in changes:
            radii = get_radii(atoms)
            if radii.shape != self._radii.shape or not np.array_equal(radii, self._radii):
                changes = list(changes) + ["radius"]
        return changes

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        atoms = self.atoms
        check_finite_positions(atoms, "SoftDisks")
        L, Ly, xy = get_box(atoms)
        radii = get_radii(atoms)
        plist = pair_list(atoms.positions[:, :2], radii, L, Ly, xy)
        res = evaluate_contacts(plist, self.k, self.alpha)
        forces = np.zeros((len(atoms), 3))
        forces[:, :2] = res["forces"]
        self.results = {
            "energy": res["energy"],
            "free_energy": res["energy"],
            "forces": forces,
            "stress": stress_from_virial(res["virial"], L * Ly)[2],
            "contact_numbers": res["contact_numbers"],
        }
        self._contacts = res["contacts"]
        self._radii = radii.copy()

    def get_pressure(self, atoms=None):
        """2D pressure p = (tau_xx + tau_yy)/2 = -(s_xx + s_yy)/2, units of k."""
        s = self.get_property("stress", atoms)
        return -0.5 * float(s[0] + s[1])

    def get_shear_stress(self, atoms=None):
        """Shear stress sigma = -tau_xy = s_xy (positive under positive rate), units of k."""
        return float(self.get_property("stress", atoms)[5])

    def get_contact_numbers(self, atoms=None):
        """Number of contacts of each disk (N,)."""
        return self.get_property("contact_numbers", atoms)

    def get_contacts(self, atoms=None):
        """Pairs (i, j), i < j, of disks in contact, shape (M, 2).

        A pair touching through two images appears twice; a disk's contact
        with its own image is not listed.
        """
        self.get_property("forces", atoms)
        return self._contacts.copy()
