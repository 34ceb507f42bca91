"""Checking a user's table and turning it into arrays for a collapse fit."""

import dataclasses
import functools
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
    n_duplicates_dropped : int
        Exact copies of other rows left out (``duplicates='drop'``).
    """

    phi: np.ndarray
    log_x: np.ndarray
    obs: np.ndarray
    sigma: np.ndarray
    errors_given: bool
    rows: np.ndarray
    n_table_rows: int = 0
    n_duplicates_dropped: int = 0

    def __len__(self):
        return len(self.phi)

    @functools.cached_property
    def curve(self):
        """Curve index of each row (0 .. number of distinct phi - 1, in the order of phi)."""
        return np.unique(self.phi, return_inverse=True)[1].ravel()

    def count_curves(self, selected):
        """Number of distinct phi among the rows where ``selected`` is True."""
        return int(np.count_nonzero(np.bincount(self.curve[selected])))

    def with_obs(self, obs):
        """A copy with other observations (same points): used by the bootstrap."""
        return dataclasses.replace(self, obs=np.asarray(obs, float))

    def spread_subset(self, max_rows):
        """A copy with at most about ``max_rows`` rows, spread evenly over each curve's rates.

        Every curve (phi) keeps the same fraction of its rows (at least 2,
        or all it has), taken evenly along its sorted rates so that the
        smallest and largest rate stay in.  Deterministic: no random draw.
        Returns ``self`` when the table has no more than ``max_rows`` rows.

        Parameters
        ----------
        max_rows : int
            Target number of rows.
        """
        if max_rows is None or len(self) <= max_rows:
            return self
        order = np.lexsort((self.log_x, self.phi))
        _, starts, counts = np.unique(self.phi[order], return_index=True, return_counts=True)
        fraction = max_rows / len(self)
        picked = []
        for start, count in zip(starts, counts):
            k = min(count, max(2, int(round(count * fraction))))
            picked.append(order[start + np.unique(np.round(np.linspace(0, count - 1, k)).astype(int))])
        idx = np.sort(np.concatenate(picked))
        return dataclasses.replace(self, phi=self.phi[idx], log_x=self.log_x[idx], obs=self.obs[idx],
                                   sigma=self.sigma[idx], rows=self.rows[idx])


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


def _rows(labels, limit=3):
    """'row 3' or 'rows 3, 7, 9 and 4 more' (at most ``limit`` labels shown)."""
    labels = list(labels)
    head = ", ".join(map(str, labels[:limit]))
    more = f" and {len(labels) - limit} more" if len(labels) > limit else ""
    return f"{'row' if len(labels) == 1 else 'rows'} {head}{more}"


def _check_duplicates(frame, labels, duplicates, phi_col, rate_col):
    """Mask of the rows of ``frame`` to keep; refuses repeated (phi, rate) points.

    A collapse treats every row as an independent measurement, so a row
    given twice would count twice (a doubled table shrinks the errors by
    sqrt(2)), and two different values at one (phi, rate) are a conflict
    the fit cannot resolve.  ``duplicates='drop'`` keeps the first of rows
    that agree in every column used (phi, rate, value, error); rows that
    share (phi, rate) but differ are always refused.  ``labels`` are the
    table's index labels of the rows, for the message.
    """
    if duplicates not in ("refuse", "drop"):
        raise CollapseInputError(f"duplicates must be 'refuse' or 'drop', not {duplicates!r}")
    frame = frame.reset_index(drop=True)
    exact = frame.duplicated(keep="first").to_numpy()
    if exact.any() and duplicates == "refuse":
        copy = int(np.flatnonzero(exact)[0])
        first = int(np.flatnonzero((frame == frame.iloc[copy]).all(axis=1).to_numpy())[0])
        raise CollapseInputError(
            f"{int(exact.sum())} row(s) repeat another row exactly, e.g. row {labels[copy]} = "
            f"row {labels[first]} ({phi_col} {frame.phi[first]:g}, {rate_col} {frame.rate[first]:g}); "
            "each row counts as an independent point, so remove the copies "
            "(or drop them with duplicates='drop', CLI --duplicates drop)")
    keep = ~exact
    clash = np.zeros(len(frame), bool)
    clash[keep] = frame[keep].duplicated(["phi", "rate"], keep=False).to_numpy()
    if clash.any():
        points = frame[clash].groupby(["phi", "rate"], sort=False)
        (phi, rate), rows = next(iter(points))
        raise CollapseInputError(
            f"{points.ngroups} ({phi_col}, {rate_col}) point(s) have rows with different values "
            "or errors, "
            f"e.g. {_rows(labels[rows.index])} at {phi_col} {phi:g}, {rate_col} {rate:g} "
            f"(value {', '.join(f'{v:.6g}' for v in rows['value'][:3])}); "
            "give one row per point (average repeated measurements, with the error of the mean)")
    return keep


def prepare_data(table, form, *, phi_col="phi", rate_col="rate", value_col="value",
                 error_col=None, rate_min=None, rate_max=None, error_floor=0.05,
                 duplicates="refuse"):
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
    duplicates : {'refuse', 'drop'}
        Rows that repeat another row exactly (same phi, rate, value and
        error) are refused, or dropped with 'drop'.  Rows with the same
        (phi, rate) and different values are always refused.  Checked on
        the rows inside the rate window.

    Raises
    ------
    CollapseInputError
        Missing columns, NaN, non-positive rates (anywhere in the table), a
        control value outside the form's ``control_range`` (phi outside
        (0, 1) for a packing fraction), non-positive values on a log scale,
        non-positive errors, repeated or conflicting (phi, rate) rows, or an
        empty window.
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
    # messages name rows by index label, or by position where the labels repeat (pd.concat)
    labels = table.index.to_numpy() if table.index.is_unique else np.arange(len(table))
    if (rate <= 0).any():
        # every form uses ln(rate) (or ln L): as a log axis or inside a power
        bad = labels[rate <= 0]
        raise CollapseInputError(
            f"rate column {rate_col!r} has {len(bad)} non-positive value(s) ({_rows(bad)}); "
            "the collapse uses its logarithm")
    if form.control_range is not None:
        lo, hi = form.control_range
        outside = (phi <= lo) | (phi >= hi)
        if outside.any():
            first = int(np.flatnonzero(outside)[0])
            raise CollapseInputError(
                f"phi column {phi_col!r} has {int(outside.sum())} value(s) outside ({lo:g}, {hi:g}), "
                f"e.g. {phi[first]:g} in row {labels[first]}; a packing fraction lies "
                f"strictly between {lo:g} and {hi:g}")
    keep = np.ones(len(table), bool)
    if rate_min is not None:
        keep &= rate >= rate_min
    if rate_max is not None:
        keep &= rate <= rate_max
    if not keep.any():
        raise CollapseInputError(
            f"no rows left in the rate window [{rate_min}, {rate_max}] "
            f"(rates span {rate.min():.3g} .. {rate.max():.3g})")
    used = {"phi": phi[keep], "rate": rate[keep], "value": value[keep]}
    if err is not None:
        used["err"] = err[keep]
    unique = _check_duplicates(pd.DataFrame(used), labels[keep], duplicates, phi_col, rate_col)
    keep[keep] = unique
    phi, rate, value = phi[keep], rate[keep], value[keep]
    err = None if err is None else err[keep]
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
                        n_table_rows=len(table), n_duplicates_dropped=int((~unique).sum()))
