"""Checking a user's table and turning it into arrays for a collapse fit."""

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .errors import CollapseInputError


@dataclass
class CollapseData:
    """One observable's table as arrays, after the static (rate) window.

    Attributes
    ----------
    phi : ndarray
        Control parameter (packing fraction phi; rho for finite-size scaling).
    log_x : ndarray
        ln of the driving variable (shear rate in 1/t0; system size L).
    obs : ndarray
        ln y for log-scale forms, y otherwise.
    sigma : ndarray
        One-sigma error of ``obs``: err/value on a log scale, err otherwise.
    errors_given : bool
        False when the table had no error column and ``sigma`` is a floor.
    rows : ndarray
        Index labels of the used rows in the original table.
    n_table_rows : int
        Rows of the original table, before the rate window.
    """

    phi: np.ndarray
    log_x: np.ndarray
    obs: np.ndarray
    sigma: np.ndarray
    errors_given: bool
    rows: np.ndarray
    n_table_rows: int = 0

    def __len__(self):
        return len(self.phi)

    def with_obs(self, obs):
        """A copy with other observations (same points): used by the bootstrap."""
        return CollapseData(self.phi, self.log_x, np.asarray(obs, float), self.sigma,
                            self.errors_given, self.rows, self.n_table_rows)


def _column(table, name, role):
    if name not in table.columns:
        raise CollapseInputError(
            f"table has no {role} column {name!r} (columns: {', '.join(map(str, table.columns))})")
    col = pd.to_numeric(table[name], errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(col)
    if bad.any():
        raise CollapseInputError(
            f"{role} column {name!r} has {int(bad.sum())} NaN/infinite/non-numeric value(s)")
    return col


def prepare_data(table, form, *, phi_col="phi", rate_col="rate", value_col="value",
                 error_col=None, rate_min=None, rate_max=None, error_floor=0.05):
    """Validate a table and return :class:`CollapseData`.

    Parameters
    ----------
    table : pandas.DataFrame or str or os.PathLike
        One row per (phi, rate) point; a path is read with ``pandas.read_csv``.
    form : ScalingForm
        Decides whether values must be positive (log scale).
    phi_col, rate_col, value_col, error_col : str
        Column names; ``error_col=None`` means no errors (a floor is used and
        the fit's errors are scaled by the reduced chi2).
    rate_min, rate_max : float, optional
        Keep rows with rate_min <= rate <= rate_max (inclusive).
    error_floor : float
        Error of ``obs`` when no error column is given (relative on a log scale).

    Raises
    ------
    CollapseInputError
        Missing columns, NaN, non-positive values on a log scale, non-positive
        errors, or an empty window.
    """
    if not isinstance(table, pd.DataFrame):
        try:
            table = pd.read_csv(table)
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise CollapseInputError(f"cannot read table {table!s}: {exc}") from None
    if len(table) == 0:
        raise CollapseInputError("table is empty")
    phi = _column(table, phi_col, "phi")
    rate = _column(table, rate_col, "rate")
    value = _column(table, value_col, "value")
    err = None if error_col is None else _column(table, error_col, "error")
    keep = np.ones(len(table), bool)
    if rate_min is not None:
        keep &= rate >= rate_min
    if rate_max is not None:
        keep &= rate <= rate_max
    if not keep.any():
        raise CollapseInputError(
            f"no rows left in the rate window [{rate_min}, {rate_max}] "
            f"(rates span {rate.min():.3g} .. {rate.max():.3g})")
    phi, rate, value = phi[keep], rate[keep], value[keep]
    err = None if err is None else err[keep]
    if (rate <= 0).any():
        # every form uses ln(rate) (or ln L): as a log axis or inside a power
        raise CollapseInputError(
            f"rate column {rate_col!r} has {int((rate <= 0).sum())} non-positive value(s); "
            "the collapse uses its logarithm")
    log_x = np.log(rate)
    if form.log_y:
        if (value <= 0).any():
            raise CollapseInputError(
                f"value column {value_col!r} has {int((value <= 0).sum())} non-positive value(s); "
                "a log-log collapse needs positive values")
        obs = np.log(value)
    else:
        obs = value
    if err is None:
        sigma = np.full(len(obs), float(error_floor))
    else:
        if (err <= 0).any():
            raise CollapseInputError(
                f"error column {error_col!r} has {int((err <= 0).sum())} non-positive value(s)")
        sigma = err / value if form.log_y else err
    return CollapseData(phi=phi, log_x=log_x, obs=obs, sigma=np.abs(sigma),
                        errors_given=err is not None, rows=table.index.to_numpy()[keep],
                        n_table_rows=len(table))
