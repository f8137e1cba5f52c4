"""Sieve analysis of drill cuttings (thesis Appendix D, ARMA 15-764; SPEC §7).

Two files, read and checked completely before anything is computed:

* the sieve data, one CSV in long form ``sample_id, mesh_um, retained_g`` with one row
  per sieve and the pan as ``mesh_um = 0`` -> :func:`load_sieves`;
* an optional samples CSV, ``sample_id`` with any of ``depth_m, wob_n, rop_m_h, rpm, bit,
  tool, formation`` -> :func:`load_samples`.

Per sample (:func:`analyse_sample`): the weight % retained on each sieve, the cumulative %
retained and passing, the coarseness index CI (the sum of the cumulative % retained over
every sieve and the pan, Appendix D Table 1), and the Rosin–Rammler fit R(x) =
exp(−(x/d′)^m) of the cumulative fraction retained R at sieve size x: the least-squares
line ln(−ln R) = m ln x − m ln d′ over the sieves with 0 < R < 1 (x in µm, the pan
excluded), whose covariance gives the standard error of m and, by the delta method, of d′
(the size that 36.79 % of the mass is coarser than). With a samples file, the ROP
normalised to 100 rpm, ROP_n = ROP·100/rpm (Appendix D eq. 1). :func:`analyse` does it
for every sample and returns a :class:`CuttingsResult` (the SPEC §7 table and the JSON).

Refusals are :class:`identification.data.DataError` naming the file, line and column:
the shared CSV reader's (missing, duplicate or empty columns, ragged rows, empty files),
non-numeric, NaN or infinite cells, magnitudes beyond the reader's bounds (1e15 in any column, a
sieve above 1 m, a sieved mass above 1 t: :data:`identification.data.COLUMN_MAX`), control or
invisible characters in text cells, negative masses or sizes, a sieve listed twice for a
sample, a sample with no pan row, no sieve above the pan or no mass at all, sizes evidently
in mm (every sieve below :data:`MESH_MIN_UM`), and, with a samples file, duplicate sample
ids, negative depth, WOB, ROP, rpm outside 1-3000 rev/min (:data:`RPM_RANGE`), WOB evidently in
kN or ROP evidently in m/s, and a sieved sample missing from the samples file. Extra columns are
ignored with one warning (:class:`CuttingsWarning`) naming them and the closest known column; a d′ more than
:data:`RR_EXTRAPOLATION_FACTOR` times outside a sample's sieves is warned of as well. The four figures are
in :mod:`identification.cuttings_plots`; the command (``drilljax cuttings``,
:func:`identification.run_cuttings`) in ``identification/_cuttings_command.py``.
:func:`regrinding_threshold` places the WOB above which the cuttings get finer again (§4.3.1:
the bit regrinds them), by a two-segment line fitted to d′ or CI against WOB.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import warnings
from pathlib import Path
from typing import Optional

import numpy as np
import pandas as pd

from identification.data import DataError, read_header, read_table

__all__ = [
    "CuttingsWarning",
    "RosinRammlerFit",
    "SampleAnalysis",
    "CuttingsResult",
    "load_sieves",
    "load_samples",
    "analyse_sample",
    "analyse",
    "coarseness_index",
    "fit_rosin_rammler",
    "rosin_rammler_retained",
    "normalised_rop",
    "regrinding_threshold",
    "RegrindingThreshold",
    "SIEVE_COLUMNS",
    "SAMPLE_COLUMNS",
    "RR_RETAINED_AT_DPRIME",
    "RR_EXTRAPOLATION_FACTOR",
]

SIEVE_COLUMNS = (("sample_id", "mesh_um", "retained_g"), ())
SAMPLE_NUMERIC = ("depth_m", "wob_n", "rop_m_h", "rpm")
SAMPLE_TEXT = ("bit", "tool", "formation")
SAMPLE_COLUMNS = (("sample_id",), SAMPLE_NUMERIC + SAMPLE_TEXT)

# The finest standard test sieve (ASTM E11 No. 635) is 20 µm: a sample whose every sieve
# is finer was evidently written in mm (Table 1's 2.36, 1.18, 0.850 ... mm).
MESH_MIN_UM = 20.0
# No drilling WOB is below 100 N (the lab rig of Chapter 5 runs at 1.2-2.3 kN, the field
# wells of Appendix D at 40-90 kN): a whole column below it is evidently in kN.
WOB_MIN_N = 100.0
# 1 cm/h is below any drilling ROP; a whole column below it is evidently in m/s.
ROP_MIN_M_H = 0.01
# A rotary drill turns at 1-3000 rev/min (field strings 30-250, lab rigs up to ~600); outside, ROP_n =
# ROP*100/rpm is no normalisation but an overflow (rpm 1e-300 gave ROP_n 8.9e302 m/h).
RPM_RANGE = (1.0, 3000.0)
RR_RETAINED_AT_DPRIME = math.exp(-1.0)  # 36.79 %: R(d') = 1/e
# A d' more than this factor beyond the sample's coarsest sieve, or below its finest, is the
# Rosin-Rammler line extrapolated far outside the data (999999 g on one sieve gave 1.3 km): warned.
RR_EXTRAPOLATION_FACTOR = 10.0


class CuttingsWarning(UserWarning):
    """A cuttings file or sample was accepted with a remark (ignored columns, a poor fit)."""


# ---------------------------------------------------------------- loading


def _read(path: Path, columns, what: str):
    """The shared reader, with columns outside ``columns`` ignored under one warning (SPEC §5)."""
    required, optional = columns
    known = tuple(required) + tuple(optional)
    header = read_header(path)
    extra = tuple(c for c in header if c and c not in known)
    table = read_table(path, (required, tuple(optional) + extra), what=what)
    if extra:
        hints = []
        for name in extra:
            hit = difflib.get_close_matches(name, known, n=1)
            hints.append(f"{name!r} (did you mean {hit[0]!r}?)" if hit else repr(name))
        warnings.warn(f"{path}: ignored column{'s' if len(extra) > 1 else ''} {', '.join(hints)}; "
                      f"a {what} has {', '.join(known)}", CuttingsWarning, stacklevel=3)
    return table


def _ids(table, column: str = "sample_id") -> list:
    ids = table.strings(column)
    for i, value in enumerate(ids):
        if value == "":
            raise table.error("an empty sample id", i, column)
    return ids


def _nonnegative(table, column: str, values: np.ndarray, *, strict: bool = False) -> None:
    bad = values <= 0 if strict else values < 0
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise table.error(f"value {values[i]:.6g} must be {'> 0' if strict else '>= 0'}", i, column)


def load_sieves(path) -> pd.DataFrame:
    """Load a sieve CSV (SPEC §7): ``sample_id, mesh_um, retained_g``, the pan as ``mesh_um = 0``.

    Returns:
      DataFrame ``sample_id`` (str), ``mesh_um`` [µm], ``retained_g`` [g], ``line`` (the
      row's line in the file): samples in order of first appearance, each sample's sieves
      from the coarsest to the pan. ``frame.attrs["source"]`` is the path.

    Raises:
      DataError naming the file, line and column (module docstring).
    """
    path = Path(path)
    table = _read(path, SIEVE_COLUMNS, "sieve file")
    ids = _ids(table)
    mesh = table.numbers("mesh_um")
    _nonnegative(table, "mesh_um", mesh)
    mass = table.numbers("retained_g")
    _nonnegative(table, "retained_g", mass)

    rows_of: dict[str, list[int]] = {}
    for i, sample in enumerate(ids):
        rows_of.setdefault(sample, []).append(i)
    for sample, rows in rows_of.items():
        seen: dict[float, int] = {}
        for i in rows:
            if mesh[i] in seen:
                what = "the pan (mesh_um = 0)" if mesh[i] == 0 else f"sieve {mesh[i]:g} µm"
                raise table.error(f"{what} listed twice for sample {sample!r} "
                                  f"(first on line {table.lines[seen[mesh[i]]]})", i, "mesh_um")
            seen[mesh[i]] = i
        first = rows[0]
        if 0.0 not in seen:
            raise table.error(f"sample {sample!r} has no pan row (mesh_um = 0); give the pan, "
                              "with 0 g if it held nothing", first, "mesh_um")
        if len(seen) < 2:
            raise table.error(f"sample {sample!r} has only the pan; at least one sieve above it is needed",
                              first, "mesh_um")
        if mass[rows].sum() <= 0:
            raise table.error(f"sample {sample!r} has no mass: every retained_g is 0", first, "retained_g")
    sieves = mesh[mesh > 0]
    if sieves.max() < MESH_MIN_UM:
        i = int(np.flatnonzero(mesh == sieves.max())[0])
        raise table.error(f"every sieve is below {MESH_MIN_UM:g} µm (largest {sieves.max():g}): this looks "
                          "like mm; sizes are in µm (2.36 mm = 2360 µm)", i, "mesh_um")

    order = [i for rows in rows_of.values() for i in sorted(rows, key=lambda r: (mesh[r] == 0, -mesh[r]))]
    frame = pd.DataFrame({"sample_id": [ids[i] for i in order], "mesh_um": mesh[order],
                          "retained_g": mass[order], "line": table.lines[order]})
    frame.attrs["source"] = str(path)
    return frame


def load_samples(path, sample_ids=None) -> pd.DataFrame:
    """Load a samples CSV (SPEC §7): ``sample_id`` and any of ``depth_m, wob_n, rop_m_h, rpm, bit, tool, formation``.

    Args:
      path: the file.
      sample_ids: if given, the sieved samples; one absent from the file is refused by
        :func:`analyse` (which knows the sieve file's line), one in the file but not sieved
        is dropped with a warning here.

    Returns:
      DataFrame indexed by ``sample_id`` (file order) with the columns the file has, numeric
      ones as float64 (SI except ``rop_m_h`` [m/h] and ``rpm`` [rev/min], as named).
    """
    path = Path(path)
    table = _read(path, SAMPLE_COLUMNS, "samples file")
    ids = _ids(table)
    first: dict[str, int] = {}
    for i, sample in enumerate(ids):
        if sample in first:
            raise table.error(f"duplicate sample id {sample!r} (first on line {table.lines[first[sample]]})",
                              i, "sample_id")
        first[sample] = i
    data: dict[str, object] = {"sample_id": ids}
    for column in SAMPLE_NUMERIC:
        if not table.has(column):
            continue
        values = table.numbers(column)
        _nonnegative(table, column, values, strict=column == "rpm")
        data[column] = values
    if "wob_n" in data and 0 < data["wob_n"].max() < WOB_MIN_N:
        i = int(np.argmax(data["wob_n"]))
        raise table.error(f"every WOB is below {WOB_MIN_N:g} N (largest {data['wob_n'][i]:g}): this looks "
                          "like kN; WOB is in N (45 kN = 45000)", i, "wob_n")
    if "rpm" in data:
        outside = np.flatnonzero((data["rpm"] < RPM_RANGE[0]) | (data["rpm"] > RPM_RANGE[1]))
        if outside.size:
            i = int(outside[0])
            raise table.error(f"rpm {data['rpm'][i]:.6g} is outside {RPM_RANGE[0]:g}-{RPM_RANGE[1]:g} rev/min, "
                              "where a rotary drill turns (rpm is in rev/min: 10 rad/s = 95.5 rpm)", i, "rpm")
    if "rop_m_h" in data and 0 < data["rop_m_h"].max() < ROP_MIN_M_H:
        i = int(np.argmax(data["rop_m_h"]))
        raise table.error(f"every ROP is below {ROP_MIN_M_H:g} m/h (largest {data['rop_m_h'][i]:g}): this "
                          "looks like m/s; ROP is in m/h (1 mm/s = 3.6 m/h)", i, "rop_m_h")
    for column in SAMPLE_TEXT:
        if table.has(column):
            data[column] = table.strings(column)
    frame = pd.DataFrame(data).set_index("sample_id", drop=False)
    frame.index.name = None
    if sample_ids is not None:
        unused = [s for s in ids if s not in set(sample_ids)]
        if unused:
            shown = ", ".join(repr(s) for s in unused[:5]) + (" ..." if len(unused) > 5 else "")
            warnings.warn(f"{path}: {len(unused)} sample{'s' if len(unused) > 1 else ''} with no sieve data "
                          f"ignored: {shown}", CuttingsWarning, stacklevel=2)
            frame = frame.loc[[s for s in ids if s not in unused]]
    frame.attrs["source"] = str(path)
    return frame


# ---------------------------------------------------------------- analysis


@dataclasses.dataclass(frozen=True)
class RosinRammlerFit:
    """The line ln(−ln R) = m ln x + b over ``x_um`` (the sieves with 0 < R < 1); d′ = exp(−b/m).

    The standard errors are those of the line's coefficients, d′'s by the delta method on
    ln d′ = −b/m. R is cumulative: one weighing error on a sieve moves R on that sieve and
    on every finer one, so the points' errors are correlated and the textbook OLS
    covariance s²(XᵀX)⁻¹ understates the spread (by about 3× on Appendix D's sieves, where
    only ~50 % of noisy samples hold the truth within 2 of those standard errors). The
    standard errors here (``errors="fractions"``, the default) take the errors to be
    independent and of equal variance in the mass fractions on each sieve and the pan,
    carried into the points by the Jacobian J of y = ln(−ln R) with respect to the fractions
    (R normalised by the total): Cov(b, m) = σ² A J Jᵀ Aᵀ with A = (XᵀX)⁻¹Xᵀ and σ² =
    SSR / tr(M J Jᵀ M), M = I − XA, unbiased for the line's residuals. ``ols_*`` keep the
    textbook values. NaN where the points do not allow them (fewer than 2 points: no line;
    2 points: no residual degrees of freedom).
    """

    dprime_um: float
    dprime_um_stderr: float
    m: float
    m_stderr: float
    intercept: float
    r2: float
    x_um: np.ndarray
    retained_fraction: np.ndarray
    ols_dprime_um_stderr: float = math.nan
    ols_m_stderr: float = math.nan

    @property
    def n_points(self) -> int:
        return int(self.x_um.size)

    def retained(self, x_um) -> np.ndarray:
        """The fitted R(x) [fraction]."""
        return rosin_rammler_retained(x_um, self.dprime_um, self.m)

    def to_json_dict(self) -> dict:
        return {"dprime_um": {"value": self.dprime_um, "stderr": self.dprime_um_stderr,
                              "ols_stderr": self.ols_dprime_um_stderr},
                "m": {"value": self.m, "stderr": self.m_stderr, "ols_stderr": self.ols_m_stderr},
                "intercept": self.intercept, "r2": self.r2, "points": self.n_points, "x_um": self.x_um.tolist(),
                "retained_fraction": self.retained_fraction.tolist()}


def rosin_rammler_retained(x_um, dprime_um: float, m: float) -> np.ndarray:
    """R(x) = exp(−(x/d′)^m): the mass fraction coarser than x."""
    return np.exp(-np.power(np.asarray(x_um, dtype=float) / dprime_um, m))


def _stderr(cov: np.ndarray, b: float, m: float, dprime: float) -> tuple:
    """(SE of d′ by the delta method on ln d′ = −b/m, SE of m) from Cov(b, m)."""
    grad = np.array([-1.0 / m, b / m**2])
    return dprime * math.sqrt(max(float(grad @ cov @ grad), 0.0)), math.sqrt(max(float(cov[1, 1]), 0.0))


def fit_rosin_rammler(x_um, retained_fraction, *, errors: str = "fractions") -> RosinRammlerFit:
    """Least-squares Rosin–Rammler line through the points with 0 < R < 1 and x > 0 (SPEC §7).

    Args:
      x_um: sieve sizes [µm], any order; give every sieve of the sample (those with R = 0
        or R = 1 are left out of the line but still carry weighing errors into the rest).
      retained_fraction: the cumulative fraction retained R on each (0-1).
      errors: ``"fractions"`` (default): standard errors for independent errors in the
        fractions on each sieve (see :class:`RosinRammlerFit`), the pan holding 1 − R of the
        finest sieve; ``"independent"``: the textbook OLS ones (then equal to ``ols_*``).
    """
    if errors not in ("fractions", "independent"):
        raise ValueError(f"errors must be 'fractions' or 'independent', not {errors!r}")
    x_all = np.asarray(x_um, dtype=float)
    r_all = np.asarray(retained_fraction, dtype=float)
    order = np.argsort(-x_all, kind="stable")
    x_all, r_all = x_all[order], r_all[order]
    # A cumulative fraction that only rounding put a hair above 0 or below 1 is still 0 or 1.
    keep = (x_all > 0) & (r_all > 1e-12) & (r_all < 1 - 1e-12)
    x, r = x_all[keep], r_all[keep]
    nan = math.nan
    if x.size < 2 or np.ptp(np.log(x)) == 0:
        return RosinRammlerFit(nan, nan, nan, nan, nan, nan, x, r)
    lx, y = np.log(x), np.log(-np.log(r))
    design = np.column_stack([np.ones_like(lx), lx])
    (b, m), *_ = np.linalg.lstsq(design, y, rcond=None)
    residual = y - (b + m * lx)
    ssr = float(residual @ residual)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ssr / ss_tot if ss_tot > 0 else nan
    log_dprime = -b / m if m > 1e-9 else nan
    if not (math.isfinite(log_dprime) and abs(log_dprime) < 700):  # R the same on every sieve: no line
        return RosinRammlerFit(nan, nan, float(m), nan, float(b), r2, x, r)
    dprime = math.exp(log_dprime)
    dof = x.size - 2
    if dof <= 0:
        return RosinRammlerFit(dprime, nan, float(m), nan, float(b), r2, x, r)
    xtx_inv = np.linalg.inv(design.T @ design)
    ols_dprime_se, ols_m_se = _stderr(ssr / dof * xtx_inv, b, m, dprime)
    if errors == "independent":
        return RosinRammlerFit(dprime, ols_dprime_se, float(m), ols_m_se, float(b), r2, x, r,
                               ols_dprime_se, ols_m_se)
    # Fractions f on each sieve (coarsest first) and the pan sum to 1; R_i = sum_{j<=i} f_j / sum f.
    n_f = x_all.size + 1
    lower = np.tri(n_f, n_f)[: x_all.size]  # row i: 1 for the fractions on sieve i and coarser
    jac_r = (lower - r_all[:, None])[keep]  # dR_i/df_j at sum f = 1
    jac = jac_r / (r * np.log(r))[:, None]  # dy_i/df_j
    a = xtx_inv @ design.T
    resid_maker = np.eye(x.size) - design @ a
    scale = float(np.trace(resid_maker @ jac @ jac.T @ resid_maker))
    if not scale > 0:  # pragma: no cover - a line through every fraction's error
        return RosinRammlerFit(dprime, ols_dprime_se, float(m), ols_m_se, float(b), r2, x, r,
                               ols_dprime_se, ols_m_se)
    cov = ssr / scale * (a @ jac @ jac.T @ a.T)
    dprime_se, m_se = _stderr(cov, b, m, dprime)
    return RosinRammlerFit(dprime, dprime_se, float(m), m_se, float(b), r2, x, r, ols_dprime_se, ols_m_se)


def coarseness_index(cumulative_retained_pct) -> float:
    """CI: the sum of the cumulative % retained over every sieve and the pan (Appendix D Table 1)."""
    return float(np.sum(cumulative_retained_pct))


def normalised_rop(rop, rpm):
    """ROP_n = ROP·100/rpm (Appendix D eq. 1): the ROP at 100 rpm, in ROP's unit."""
    return np.asarray(rop, dtype=float) * 100.0 / np.asarray(rpm, dtype=float)


# A regrinding threshold needs this many distinct WOBs: two on each side of the break and one more.
REGRIND_MIN_WOBS = 5
# ... and a two-segment line whose squared residuals are at most this fraction of a straight
# line's: the bend must explain most of the scatter (the shipped example, a true break at 72 kN
# under 0.3 g of weighing noise: 0.0008 for d', 0.005 for CI; found at 71.7 and 71.8 kN).
REGRIND_MAX_SSR_RATIO = 0.5


@dataclasses.dataclass(frozen=True)
class RegrindingThreshold:
    """The break of a continuous two-segment line y = a + b·WOB + c·max(WOB − WOB_t, 0) fitted to a
    cuttings size (d′ or CI) against WOB, least squares with WOB_t scanned (§4.3.1, Appendix D).

    ``detected``: the size rises below WOB_t and falls above it (the bit regrinds its cuttings),
    over at least :data:`REGRIND_MIN_WOBS` distinct WOBs, and the bend explains most of the
    scatter (``ssr_ratio``, the two-segment line's SSR over a straight line's, at most
    :data:`REGRIND_MAX_SSR_RATIO`); otherwise ``reason`` says why. WOB in N, slopes per N.
    """

    wob_n: float
    slope_below: float
    slope_above: float
    ssr_ratio: float
    detected: bool
    reason: str
    coefficients: tuple = (math.nan, math.nan, math.nan)
    ssr_line: float = math.nan  # a straight line's sum of squared residuals
    breaks_n: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    ssr: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    def line(self, wob_n) -> np.ndarray:
        """The fitted two-segment line at ``wob_n`` [N]."""
        a, b, c = self.coefficients
        w = np.asarray(wob_n, dtype=float)
        return a + b * w + c * np.maximum(w - self.wob_n, 0.0)


def regrinding_threshold(wob_n, size, n_breaks: int = 401) -> RegrindingThreshold:
    """The WOB above which the cuttings get finer again (see :class:`RegrindingThreshold`).

    Args:
      wob_n: each sample's WOB [N].
      size: each sample's d′ [µm] or CI (non-finite samples are left out).
      n_breaks: break points scanned between the second-smallest and second-largest WOB.
    """
    w = np.asarray(wob_n, dtype=float)
    y = np.asarray(size, dtype=float)
    keep = np.isfinite(w) & np.isfinite(y)
    w, y = w[keep], y[keep]
    distinct = np.unique(w)
    if distinct.size < REGRIND_MIN_WOBS:
        return RegrindingThreshold(math.nan, math.nan, math.nan, math.nan, False,
                                   f"{distinct.size} distinct WOBs; a threshold needs {REGRIND_MIN_WOBS}")
    breaks = np.linspace(distinct[1], distinct[-2], n_breaks)
    ssr, coefs = [], []
    for w0 in breaks:
        design = np.column_stack([np.ones_like(w), w, np.maximum(w - w0, 0.0)])
        coef, *_ = np.linalg.lstsq(design, y, rcond=None)
        ssr.append(float(np.sum((y - design @ coef) ** 2)))
        coefs.append(coef)
    ssr = np.array(ssr)
    k = int(np.argmin(ssr))
    a, b, c = (float(v) for v in coefs[k])
    line = np.polyfit(w, y, 1)
    ssr_line = float(np.sum((y - np.polyval(line, w)) ** 2))
    ratio = ssr[k] / ssr_line if ssr_line > 0 else math.nan
    if not (b > 0 and b + c < 0):
        reason = "the size does not rise and then fall with WOB"
    elif not ratio <= REGRIND_MAX_SSR_RATIO:
        reason = (f"the bend explains too little: SSR {ratio:.2f} of a straight line's "
                  f"(at most {REGRIND_MAX_SSR_RATIO:g})")
    else:
        reason = ""
    return RegrindingThreshold(float(breaks[k]), b, b + c, float(ratio), not reason, reason, (a, b, c), ssr_line,
                               breaks, ssr)


@dataclasses.dataclass(frozen=True)
class SampleAnalysis:
    """One sample's sieve analysis. Arrays run from the coarsest sieve to the pan (mesh 0)."""

    sample_id: str
    mesh_um: np.ndarray
    retained_g: np.ndarray
    weight_pct: np.ndarray
    cumulative_retained_pct: np.ndarray
    cumulative_passing_pct: np.ndarray
    coarseness_index: float
    rosin_rammler: RosinRammlerFit

    @property
    def total_g(self) -> float:
        return float(self.retained_g.sum())

    def table(self) -> pd.DataFrame:
        """Appendix D Table 1's layout: per sieve, weight % and cumulative % retained (and passing)."""
        return pd.DataFrame({"mesh_um": self.mesh_um, "retained_g": self.retained_g,
                             "weight_pct": self.weight_pct,
                             "cumulative_retained_pct": self.cumulative_retained_pct,
                             "cumulative_passing_pct": self.cumulative_passing_pct})

    def to_json_dict(self) -> dict:
        return {"sample_id": self.sample_id, "total_g": self.total_g,
                "sieves": self.table().to_dict(orient="records"),
                "coarseness_index": self.coarseness_index,
                "rosin_rammler": self.rosin_rammler.to_json_dict()}


def analyse_sample(mesh_um, retained_g, sample_id: str = "") -> SampleAnalysis:
    """Weight %, cumulative % retained and passing, CI and the Rosin–Rammler fit of one sample.

    Args:
      mesh_um: sieve sizes [µm], the pan as 0; any order.
      retained_g: mass on each [g] (or any mass unit, or weight %: only ratios matter).
    """
    mesh = np.asarray(mesh_um, dtype=float)
    mass = np.asarray(retained_g, dtype=float)
    order = np.lexsort((-mesh, mesh == 0))  # coarsest first, the pan last
    mesh, mass = mesh[order], mass[order]
    total = mass.sum()
    if not total > 0:
        raise ValueError(f"sample {sample_id!r}: no mass")
    weight = 100.0 * mass / total
    cumulative = 100.0 * np.cumsum(mass) / total
    cumulative[-1] = 100.0  # the pan holds the rest: no rounding drift in the last cell
    passing = 100.0 - cumulative
    sieve = mesh > 0
    rr = fit_rosin_rammler(mesh[sieve], cumulative[sieve] / 100.0)  # every sieve: see fit_rosin_rammler
    return SampleAnalysis(sample_id, mesh, mass, weight, cumulative, passing, coarseness_index(cumulative), rr)


@dataclasses.dataclass(frozen=True)
class CuttingsResult:
    """Every sample's analysis, the samples' own columns, and the warnings raised on the way."""

    samples: tuple
    info: Optional[pd.DataFrame]
    warnings: tuple
    source: str = ""
    samples_source: Optional[str] = None

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, sample_id: str) -> SampleAnalysis:
        for s in self.samples:
            if s.sample_id == sample_id:
                return s
        raise KeyError(sample_id)

    @property
    def sieves_um(self) -> list:
        """The union of every sample's sieve sizes, coarsest first, the pan (0) last."""
        sizes = {float(x) for s in self.samples for x in s.mesh_um}
        return sorted(sizes, key=lambda x: (x == 0, -x))

    def table(self) -> pd.DataFrame:
        """The SPEC §7 ``cuttings.csv``: one row per sample."""
        rows = []
        for s in self.samples:
            rr = s.rosin_rammler
            rows.append({"sample_id": s.sample_id, "coarseness_index": s.coarseness_index,
                         "rr_dprime_um": rr.dprime_um, "rr_dprime_um_stderr": rr.dprime_um_stderr,
                         "rr_m": rr.m, "rr_m_stderr": rr.m_stderr})
        frame = pd.DataFrame(rows)
        if self.info is not None:
            info = self.info.loc[frame.sample_id].reset_index(drop=True)
            if "rop_m_h" in info and "rpm" in info:
                frame["rop_n_m_h"] = normalised_rop(info["rop_m_h"], info["rpm"])
            for column in info.columns:
                if column != "sample_id":
                    frame[column] = info[column].to_numpy()
        return frame

    def to_json_dict(self) -> dict:
        table = self.table().set_index("sample_id", drop=False)
        samples = []
        for s in self.samples:
            entry = s.to_json_dict()
            extra = {k: v for k, v in table.loc[s.sample_id].items() if k not in entry and not k.startswith("rr_")}
            samples.append({**entry, **{k: (v.item() if hasattr(v, "item") else v) for k, v in extra.items()}})
        return {"source": self.source, "samples_file": self.samples_source, "sieves_um": self.sieves_um,
                "samples": samples, "warnings": list(self.warnings)}


def analyse(sieves, samples=None) -> CuttingsResult:
    """Analyse every sample of a sieve file (path or :func:`load_sieves` frame).

    Args:
      sieves: a sieve CSV path or the frame :func:`load_sieves` returns.
      samples: optional samples CSV path or :func:`load_samples` frame.

    Raises:
      DataError: a bad file, or a sieved sample absent from the samples file (named by the
        sieve file's line).
    """
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CuttingsWarning)
        frame = sieves if isinstance(sieves, pd.DataFrame) else load_sieves(sieves)
        source = frame.attrs.get("source", "")
        ids = list(dict.fromkeys(frame.sample_id))
        info = samples_source = None
        if samples is not None:
            info = samples if isinstance(samples, pd.DataFrame) else load_samples(samples, ids)
            samples_source = info.attrs.get("source")
            missing = [s for s in ids if s not in info.index]
            if missing:
                line = int(frame.loc[frame.sample_id == missing[0], "line"].iloc[0]) if "line" in frame else None
                raise DataError(f"sample {missing[0]!r} is not in the samples file {samples_source or ''}".rstrip(),
                                file=source or None, line=line, column="sample_id")
            info = info.loc[ids]
        results = []
        for sample_id in ids:
            rows = frame[frame.sample_id == sample_id]
            result = analyse_sample(rows.mesh_um.to_numpy(), rows.retained_g.to_numpy(), sample_id)
            rr = result.rosin_rammler
            if rr.n_points < 3:
                warnings.warn(f"sample {sample_id!r}: {rr.n_points} sieve{'s' if rr.n_points != 1 else ''} "
                              "with 0 < R < 1; the Rosin-Rammler fit needs 3 for standard errors "
                              f"({'no fit' if rr.n_points < 2 else 'no standard errors'})", CuttingsWarning,
                              stacklevel=2)
            elif not math.isfinite(rr.dprime_um):
                warnings.warn(f"sample {sample_id!r}: no Rosin-Rammler line (the cumulative % retained does not "
                              "fall with size over its sieves)", CuttingsWarning, stacklevel=2)
            else:
                sizes = result.mesh_um[result.mesh_um > 0]
                if not sizes.min() / RR_EXTRAPOLATION_FACTOR <= rr.dprime_um <= RR_EXTRAPOLATION_FACTOR * sizes.max():
                    warnings.warn(f"sample {sample_id!r}: d' = {rr.dprime_um:.4g} µm lies more than "
                                  f"{RR_EXTRAPOLATION_FACTOR:g}x outside its sieves ({sizes.min():g}-{sizes.max():g} "
                                  "µm): the Rosin-Rammler line extrapolated; check its masses", CuttingsWarning,
                                  stacklevel=2)
            results.append(result)
        sets = {tuple(r.mesh_um) for r in results}
        if len(sets) > 1:
            warnings.warn(f"the samples were not all sieved on the same sieves ({len(sets)} sets): their "
                          "coarseness indices are not comparable", CuttingsWarning, stacklevel=2)
    for note in caught:
        if issubclass(note.category, CuttingsWarning):
            notes.append(str(note.message))
        else:  # pragma: no cover - pass foreign warnings on
            warnings.warn_explicit(note.message, note.category, note.filename, note.lineno)
    for note in notes:
        warnings.warn(note, CuttingsWarning, stacklevel=2)
    return CuttingsResult(tuple(results), info, tuple(notes), source, samples_source)
