"""Scaling forms: how a table row maps to collapse coordinates (X, Y).

Every form maps the measured value y at control parameter phi and driving x
(the shear rate, or the system size L for finite-size scaling) to
coordinates (u, v) in which all curves should fall on one master curve per
branch.  For the rheology forms u = ln X and v = ln Y (log-log coordinates,
multiplicative errors: sigma_v = err / value); for finite-size scaling
u = X and v = Y (linear, as in ``fssa``).

Two-branch rheology form, dphi = phi - phi_J, branches by the sign of dphi::

    Y = y |dphi|^(-a),   X = x |dphi|^(-b),   Y = F_pm(X)

    diffusion:  y = D/rate, a = -nu, b = lambda   (|dphi|^nu D/rate = G_pm)
    length:     y = xi,     a = -nu, b = lambda   (|dphi|^nu xi = J_pm)
    pressure:   y = p,      a = kappa, b = mu     (p/|dphi|^kappa = F_pm)
    stress:     y = sigma,  a = kappa, b = mu

Branch-free form (exactly equivalent; Olsson & Teitel's variable)::

    y = x^(a/b) H(z),   z = dphi / x^(1/b),   H(z) = |z|^a F_pm(|z|^(-b))

(proof: |z|^(-b) = x / |dphi|^b = X and |dphi|^a = x^(a/b) |z|^a).  The
sign of z carries the branch, and H is smooth through z = 0, so points at
phi = phi_J are regular here while they are singular (X -> infinity) in
the two-branch form.

Finite-size scaling (the form ``fssa`` fits; linear coordinates)::

    y L^(-zeta/nu) = f((rho - rho_c) L^(1/nu))
"""

import numpy as np

def internal_name(name):
    """lmfit-safe name of a public parameter name (``lambda`` -> ``lam``, ``lambda_D`` -> ``lam_D``)."""
    if name == "lambda" or name.startswith("lambda_"):
        return "lam" + name[len("lambda"):]
    return name


def public_name(name):
    """Inverse of :func:`internal_name`."""
    if name == "lam" or name.startswith("lam_"):
        return "lambda" + name[len("lam"):]
    return name


class ScalingForm:
    """Base class: a map (phi, x, y) -> (u, v) with named parameters.

    Attributes
    ----------
    name : str
        Short name used in reports.
    param_names : tuple of str
        Public parameter names, the control-point name (``phi_J``) first.
    defaults : dict
        name -> (initial value, lower bound, upper bound); ``None`` bounds of
        the control point are taken from the data.
    n_branches : int
        2 (by the sign of dphi) or 1.
    log_y, log_x : bool
        Whether v = ln Y (values must be > 0, errors are relative) and whether
        u is ln X (x must be > 0).
    control_range : (float, float) or None
        Open interval the control column must lie in ((0, 1) for a packing
        fraction); None: any finite value (rho of finite-size scaling).
    """

    name = "form"
    param_names = ()
    defaults = {}
    n_branches = 1
    control_range = None
    log_y = True
    log_x = True
    x_label = "X"
    y_label = "Y"

    @property
    def center(self):
        """Name of the critical control value (phi_J, rho_c)."""
        return self.param_names[0]

    def coordinates(self, p, data):
        """Collapse coordinates.

        Parameters
        ----------
        p : dict
            Public parameter name -> value.
        data : CollapseData
            The prepared table.

        Returns
        -------
        u, v, sigma, branch : ndarray
            Abscissa, ordinate, one-sigma error of v, branch label (0 or 1).
        """
        raise NotImplementedError

    def observed(self, p, data, v):
        """Inverse map: the measured quantity (ln y or y) whose ordinate is v."""
        raise NotImplementedError

    def plot_x(self, p, data, u):
        """The scaling variable X shown on plots, from the fit abscissa u."""
        return np.exp(u) if self.log_x else u

    def derived(self, p):
        """Derived exponents, name -> value (errors are propagated by the fit)."""
        return {}


class TwoBranchForm(ScalingForm):
    """``Y = y |dphi|^(-a)``, ``X = x |dphi|^(-b)``, one master curve per sign of dphi.

    Parameters
    ----------
    name : str
        Name of the observable.
    a_name, b_name : str
        Parameter names of the exponents of Y and X.
    a_sign : {+1, -1}
        a = a_sign * p[a_name] (diffusion uses a = -nu).
    center : str
        Name of the critical control value.
    defaults : dict, optional
        name -> (initial, lower, upper).
    derived : callable, optional
        p -> dict of derived exponents.
    labels : (str, str), optional
        Axis labels of X and Y for plots.
    """

    n_branches = 2

    def __init__(self, name="two-branch", a_name="a", b_name="b", a_sign=1, center="phi_J",
                 defaults=None, derived=None, labels=None):
        self.name = name
        self.a_name, self.b_name, self.a_sign = a_name, b_name, a_sign
        self.param_names = (center, a_name, b_name)
        self.defaults = {center: (None, None, None), a_name: (1.0, -5.0, 5.0),
                         b_name: (2.0, 0.1, 10.0)}
        self.defaults.update(defaults or {})
        self._derived = derived or (lambda p: {f"{a_name}/{b_name}": p[a_name] / p[b_name]})
        self.x_label, self.y_label = labels or ("x |dphi|^-b", "y |dphi|^-a")
        # phi_J is a packing fraction: rows outside (0, 1) are impossible, not data
        self.control_range = (0.0, 1.0) if center == "phi_J" else None

    def exponents(self, p):
        """(a, b) of ``Y = y |dphi|^-a``, ``X = x |dphi|^-b``."""
        return self.a_sign * p[self.a_name], p[self.b_name]

    def coordinates(self, p, data):
        a, b = self.exponents(p)
        dphi = data.phi - p[self.center]
        with np.errstate(divide="ignore"):
            log_dphi = np.log(np.abs(dphi))
        return (data.log_x - b * log_dphi, data.obs - a * log_dphi, data.sigma,
                (dphi > 0).astype(np.int8))

    def observed(self, p, data, v):
        a, _ = self.exponents(p)
        with np.errstate(divide="ignore"):
            return v + a * np.log(np.abs(data.phi - p[self.center]))

    def derived(self, p):
        return self._derived(p)


class BranchFreeForm(ScalingForm):
    """The branch-free equivalent of a :class:`TwoBranchForm`: y = x^(a/b) H(dphi / x^(1/b)).

    Same parameters (and values) as the two-branch form it is built from;
    the master curve ln H is one function of the signed variable
    z = dphi / x^(1/b).  H has power-law tails for ``|z| -> infinity`` (the
    small-X regimes of both branches) and is smooth through z = 0 (plastic
    flow), so ln H is fitted as a polynomial of w = asinh(z / z0), which is
    ``~ +-ln|z|`` in the tails and linear near 0; ``z0 = exp(mean ln|z|)``, a smooth
    function of the parameters, sets the scale.
    """

    n_branches = 1
    log_x = False

    def __init__(self, two_branch):
        self.two_branch = two_branch
        self.name = f"{two_branch.name} (branch-free)"
        self.param_names = two_branch.param_names
        self.defaults = two_branch.defaults
        self.control_range = two_branch.control_range
        a_name, b_name = two_branch.a_name, two_branch.b_name
        self.x_label = f"dphi / rate^(1/{b_name})"
        self.y_label = f"y rate^({'+' if two_branch.a_sign < 0 else '-'}{a_name}/{b_name})"

    def scaling_variable(self, p, data):
        """(z, z0): z = dphi / x^(1/b) and its scale ``z0 = exp(mean ln|z|)``."""
        _, b = self.two_branch.exponents(p)
        z = (data.phi - p[self.center]) * np.exp(-data.log_x / b)
        with np.errstate(divide="ignore"):
            log_abs = np.log(np.abs(z))
        finite = np.isfinite(log_abs)
        z0 = float(np.exp(log_abs[finite].mean())) if finite.any() else 1.0
        return z, z0

    def coordinates(self, p, data):
        a, b = self.two_branch.exponents(p)
        z, z0 = self.scaling_variable(p, data)
        return (np.arcsinh(z / z0), data.obs - (a / b) * data.log_x, data.sigma,
                np.zeros(len(z), np.int8))

    def plot_x(self, p, data, u):
        return self.scaling_variable(p, data)[1] * np.sinh(u)

    def observed(self, p, data, v):
        a, b = self.two_branch.exponents(p)
        return v + (a / b) * data.log_x

    def derived(self, p):
        return self.two_branch.derived(p)


class FiniteSizeForm(ScalingForm):
    """Finite-size scaling, y L^(-zeta/nu) = f((rho - rho_c) L^(1/nu)), linear coordinates.

    The table's control column holds rho, the rate column holds the system
    size L.  This is the form (and the convention) of the ``fssa`` package.
    """

    name = "finite-size"
    param_names = ("rho_c", "nu", "zeta")
    defaults = {"rho_c": (None, None, None), "nu": (1.0, 0.1, 10.0), "zeta": (0.0, -10.0, 10.0)}
    n_branches = 1
    log_y = False
    log_x = False
    x_label = "(rho - rho_c) L^(1/nu)"
    y_label = "y L^(-zeta/nu)"

    def coordinates(self, p, data):
        log_L = data.log_x
        scale = np.exp(-p["zeta"] / p["nu"] * log_L)
        u = (data.phi - p["rho_c"]) * np.exp(log_L / p["nu"])
        return u, data.obs * scale, data.sigma * scale, np.zeros(len(u), np.int8)

    def observed(self, p, data, v):
        return v * np.exp(p["zeta"] / p["nu"] * data.log_x)

    def derived(self, p):
        return {"zeta/nu": p["zeta"] / p["nu"], "1/nu": 1.0 / p["nu"]}


def _plastic_flow_d(p):
    return {"nu/lambda": p["nu"] / p["lambda"], "1-nu/lambda": 1.0 - p["nu"] / p["lambda"]}


def _plastic_flow_xi(p):
    return {"nu/lambda": p["nu"] / p["lambda"]}


def _plastic_flow_p(p):
    return {"kappa/mu": p["kappa"] / p["mu"], "mu-kappa": p["mu"] - p["kappa"]}


#: the named observables of the paper (defaults = paper values, N = 8192)
FORMS = {
    "diffusion": TwoBranchForm(
        "diffusion", "nu", "lambda", a_sign=-1,
        defaults={"nu": (1.0, 0.2, 3.0), "lambda": (4.0, 1.0, 8.0)}, derived=_plastic_flow_d,
        labels=("rate / |dphi|^lambda", "|dphi|^nu D / rate")),
    "length": TwoBranchForm(
        "length", "nu", "lambda", a_sign=-1,
        defaults={"nu": (1.0, 0.2, 3.0), "lambda": (4.0, 1.0, 8.0)}, derived=_plastic_flow_xi,
        labels=("rate / |dphi|^lambda", "|dphi|^nu xi")),
    "pressure": TwoBranchForm(
        "pressure", "kappa", "mu", a_sign=1,
        defaults={"kappa": (1.1, 0.2, 3.0), "mu": (3.5, 1.0, 8.0)}, derived=_plastic_flow_p,
        labels=("rate / |dphi|^mu", "p / |dphi|^kappa")),
    "stress": TwoBranchForm(
        "stress", "kappa", "mu", a_sign=1,
        defaults={"kappa": (1.2, 0.2, 3.0), "mu": (3.3, 1.0, 8.0)}, derived=_plastic_flow_p,
        labels=("rate / |dphi|^mu", "sigma / |dphi|^kappa")),
    "two-branch": TwoBranchForm(),
    "finite-size": FiniteSizeForm(),
}


def get_form(observable, form="two-branch"):
    """Resolve an observable name (or a :class:`ScalingForm`) and a form variant.

    Parameters
    ----------
    observable : str or ScalingForm
        One of ``diffusion``, ``length``, ``pressure``, ``stress``,
        ``two-branch`` (generic exponents a, b), ``finite-size``, or a form object.
    form : {'two-branch', 'branch-free'}
        'branch-free' turns a two-branch form into its branch-free equivalent.
    """
    from .errors import CollapseInputError
    if isinstance(observable, ScalingForm):
        base = observable
    else:
        try:
            base = FORMS[observable]
        except KeyError:
            raise CollapseInputError(
                f"unknown observable {observable!r}; choose one of {sorted(FORMS)}") from None
    if form in (None, "two-branch"):
        return base
    if form == "branch-free":
        if not isinstance(base, TwoBranchForm):
            raise CollapseInputError(f"form 'branch-free' needs a two-branch observable, not {base.name!r}")
        return BranchFreeForm(base)
    raise CollapseInputError(f"unknown form {form!r}; choose 'two-branch' or 'branch-free'")
