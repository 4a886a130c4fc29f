"""Error hierarchy of hydrorisk-gis.

Every error the package raises for a user's mistake derives from
:class:`HydroriskError` and also from the matching builtin, so callers can catch
either (``except ValueError`` keeps working).  Messages name the argument or file,
show the bad value and say how to fix it; the ``hydrorisk`` command prints them as
one line and exits with status 2.
"""

from __future__ import annotations


class HydroriskError(Exception):
    """Root of every hydrorisk-gis error."""


class InvalidArgumentError(HydroriskError, ValueError):
    """An argument has a value outside its admissible range or the wrong shape."""


class OutOfTableRangeError(InvalidArgumentError):
    """A look-up (e.g. a friction table) was asked for a point outside its range."""


class ProbabilityError(InvalidArgumentError):
    """Probabilities are negative or do not sum to one."""


class DataFileError(HydroriskError, OSError):
    """An input file is missing, unreadable or not of the expected kind."""


class CRSError(HydroriskError, ValueError):
    """A dataset has no CRS, or one that cannot be used (geographic, wrong units)."""


class GridMismatchError(HydroriskError, ValueError):
    """Two rasters that must share a grid (shape, transform, CRS) do not."""


class ConfigError(HydroriskError, ValueError):
    """The workflow configuration or a table (e.g. the fleet) is invalid."""


def check_positive(name: str, value, *, allow_zero: bool = False, hint: str = "") -> None:
    """Raise :class:`InvalidArgumentError` unless every element of *value* is finite and > 0.

    :func:`check_range` with the lower bound 0.

    Parameters
    ----------
    name : str
        Argument name used in the message.
    value : float or array_like
        Value(s) to check; NaN and infinity count as invalid.
    allow_zero : bool
        Accept zero as well.
    hint : str
        Extra text on how to fix it.
    """
    check_range(name, value, lower=0.0, lower_inclusive=allow_zero, hint=hint)


# --- the one value check below the command line (commands/options.py checks the options) -----


def check_range(name, value, *, lower=None, lower_inclusive=True, upper=None,
                upper_inclusive=True, allow_nan=False, hint=""):
    """Raise :class:`~hydrorisk_gis.errors.InvalidArgumentError` unless every element of
    *value* lies in the stated range.

    NaN is rejected unless *allow_nan* (cells outside the pavement carry NaN and pass
    through the kernels); infinities are rejected unless a bound is open on that side.
    The message names the argument, the first bad value and its index, and the fix.
    Returns the value as a float array.
    """
    import numpy as np

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidArgumentError(
            f"{name} must be a number or an array of numbers, got {value!r}"
            + (f"; {hint}" if hint else "")) from None
    if _passes(arr, lower, lower_inclusive, upper, upper_inclusive, allow_nan):
        return arr
    ok = np.ones(arr.shape, dtype=bool)
    nan = np.isnan(arr)
    with np.errstate(invalid="ignore"):
        if lower is not None:
            ok &= (arr >= lower) if lower_inclusive else (arr > lower)
        else:
            ok &= arr > -np.inf
        if upper is not None:
            ok &= (arr <= upper) if upper_inclusive else (arr < upper)
        else:
            ok &= arr < np.inf
    if allow_nan:
        ok |= nan
    if not np.all(ok):
        bad = np.argwhere(~ok)[0] if arr.ndim else ()
        shown = arr[tuple(bad)] if arr.ndim else float(arr)
        where = f" at index {tuple(int(i) for i in bad)}" if arr.ndim else ""
        parts = []
        if lower is not None:
            parts.append((">= " if lower_inclusive else "> ") + repr(lower))
        if upper is not None:
            parts.append(("<= " if upper_inclusive else "< ") + repr(upper))
        bound = " and ".join(parts) if parts else "finite"
        if lower is not None or upper is not None:
            bound = "finite and " + bound if not allow_nan else bound
        msg = f"{name} must be {bound}, got {float(shown)!r}{where}"
        if hint:
            msg += f"; {hint}"
        raise InvalidArgumentError(msg)
    return arr


def _passes(arr, lower, lower_inclusive, upper, upper_inclusive, allow_nan):
    """Fast check (a few vectorised passes, no index bookkeeping) used before the
    detailed one that builds the message."""
    import numpy as np

    with np.errstate(invalid="ignore"):
        if not allow_nan and np.isnan(arr).any():
            return False
        if lower is None:
            if (arr == -np.inf).any():
                return False
        elif (arr < lower).any() if lower_inclusive else (arr <= lower).any():
            return False
        if upper is None:
            if (arr == np.inf).any():
                return False
        elif (arr > upper).any() if upper_inclusive else (arr >= upper).any():
            return False
    return True
