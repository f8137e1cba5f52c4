"""The grid of a map: which keys can be swept, their values, the columns, the metrics.

A map sweeps two config keys that are physical parameters (fields of
``FieldStringParams``/``LabRigParams``); ``validate_grid`` checks them and every
value before any compute. Rows of map.csv are the swept keys, the SPEC §6
``summary.json`` keys, the run metadata, ``mse_pa`` and ``fault``.
"""

from __future__ import annotations

import difflib
from typing import Sequence

import numpy as np
import pandas as pd

from drilljax import _presets
from drilljax._parameters import params_class
from drilljax._simulation import Summary
from drilljax.config import SCHEMA, Config, ConfigError, key_spec, param_key

# SPEC §6 summary.json keys (in Summary order, regime last), the run metadata the
# CLI also writes to summary.json, then the map's own columns.
SUMMARY_KEYS = tuple(f for f in Summary._fields if f != "regime_code") + ("regime",)
META_KEYS = ("variant", "duration_s", "window_start_s")
EXTRA_KEYS = ("mse_pa", "fault")
COLUMNS_AFTER_KEYS = SUMMARY_KEYS + META_KEYS + EXTRA_KEYS
# With ``starts`` (drilljax map --starts): does the settled motion depend on the start?
START_KEYS = ("start_spread", "twin_spread", "settled_motion")
TWIN_KICK = 1e-6  # the twin run's change of the start kick
CHAOTIC_TWIN_SPREAD = 1e-3  # a regular cell moves ~1e-6 x its sensitivity under the twin kick
COEXISTING_START_SPREAD = 0.02  # window metrics 2 % apart between starts: another settled motion
SETTLED_MOTIONS = ("unique", "coexisting", "chaotic")


def _param_fields(variant: int) -> dict:
    """``{config key: params field}`` of a variant (the sweepable keys)."""
    return {param_key(name, variant): name for name in params_class(variant)._fields}


def sweepable_keys(variant: int) -> tuple:
    """The config keys a map can sweep in ``variant``, in schema order."""
    fields = _param_fields(variant)
    return tuple(s.full for s in SCHEMA if s.full in fields)


def _check_key(config: Config, key: str, axis: str) -> str:
    """Validate a swept key; returns its params field name. Raises ConfigError naming the key."""
    allowed = sweepable_keys(config.variant)
    listing = f"sweepable keys of a variant-{config.variant} config: {', '.join(allowed)}"
    if not isinstance(key, str) or not key:
        raise ConfigError(f"map {axis}: the key must be a 'section.key' string, got {key!r}; {listing}")
    try:
        spec = key_spec(key)
    except KeyError:
        hit = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
        hint = f"; did you mean {hit[0]}?" if hit else ""
        raise ConfigError(f"map {axis}: unknown key {key!r}{hint} ({listing})") from None
    if not spec.applies_to(config.variant):
        raise ConfigError(f"map {axis}: {key} applies to variant {spec.variants[0]} only; this config "
                          f"is variant {config.variant} ({listing})")
    fields = _param_fields(config.variant)
    if key not in fields:
        kind = {"int": "an integer", "str": "a string", "bool": "a boolean"}.get(spec.type, "a")
        raise ConfigError(
            f"map {axis}: {key} is {kind} static setting, not a physical parameter: changing it "
            f"changes the compiled program (array sizes, step counts or branches), so it cannot vary "
            f"across a map's cells; set it once with --set/Config.replace instead ({listing})")
    if (config.variant == 2 and key in ("rig.tool_stiffness_n_m", "rig.tool_damping_ns_m")
            and config.tool == "none"):
        raise ConfigError(f'map {axis}: {key} has no effect with rig.tool = "none" (top and bottom move '
                          f"as one mass); choose a tool, e.g. --set rig.tool=custom")
    return fields[key]


def _as_values(key: str, values, axis: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"map {axis} = {key}: the values must be numbers, got {values!r}") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(f"map {axis} = {key}: need a non-empty 1-D sequence of values, "
                          f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)][0]
        raise ConfigError(f"map {axis} = {key}: every value must be finite, got {bad!r}")
    if np.unique(arr).size != arr.size:
        raise ConfigError(f"map {axis} = {key}: the values must be distinct")
    return arr


def _sweep_base(config: Config, keys: Sequence[str]) -> Config:
    """The config the cells start from.

    Sweeping a variant-2 tool constant with a Table 5.2 tool means a custom tool:
    Config refuses a constant that differs from the table under a named tool.
    """
    tool_keys = ("rig.tool_stiffness_n_m", "rig.tool_damping_ns_m")
    if config.variant == 2 and any(k in tool_keys for k in keys) and config.tool in _presets.TOOL_CONSTANTS:
        return config.replace({"rig.tool": "custom", **{k: config.get(k) for k in tool_keys}})
    return config


# Sane sizes, checked before anything: a 1e8-value axis spent minutes in the per-value checks.
MAX_AXIS_VALUES = 10_000
MAX_MAP_CELLS = 1_000_000


def validate_grid(config: Config, x, y) -> tuple:
    """Check a map's axes before any compute; returns ``(base, (xkey, xs, xfield), (ykey, ys, yfield))``.

    Every value of each axis goes through ``Config.replace`` (ranges, types), and
    the four corners too, which covers the cross-key rules: they are monotone in
    each key (e.g. the history-cells rule is checked at the largest Omega_o).
    Raises ConfigError with the axis and the key named.
    """
    try:
        (xkey, xvals), (ykey, yvals) = x, y
    except (TypeError, ValueError):
        raise ConfigError("map axes must be (key, values) pairs, e.g. x=('operation.wob_n', [3e4, 5e4])") \
            from None
    xfield = _check_key(config, xkey, "x")
    yfield = _check_key(config, ykey, "y")
    if xkey == ykey:
        raise ConfigError(f"map x and y are both {xkey}: sweep two different keys")
    xs = _as_values(xkey, xvals, "x")
    ys = _as_values(ykey, yvals, "y")
    for axis, values in (("x", xs), ("y", ys)):
        if values.size > MAX_AXIS_VALUES:
            raise ConfigError(f"map {axis} has {values.size:,} values, more than {MAX_AXIS_VALUES:,}: every value is "
                              "checked before the compute and every cell simulated; sweep a coarser grid")
    if xs.size * ys.size > MAX_MAP_CELLS:
        raise ConfigError(f"map of {xs.size:,} x {ys.size:,} = {xs.size * ys.size:,} cells, more than "
                          f"{MAX_MAP_CELLS:,} (days of compute at the thesis's sizes); sweep a coarser grid or "
                          "split it into maps")
    base = _sweep_base(config, (xkey, ykey))

    def check(overrides: dict, what: str):
        try:
            return base.replace(overrides)
        except ConfigError as err:
            raise ConfigError(f"map {what}: {err}") from None

    for v in xs:
        check({xkey: float(v)}, f"x = {xkey}")
    for v in ys:
        check({ykey: float(v)}, f"y = {ykey}")
    for xv in (xs.min(), xs.max()):
        for yv in (ys.min(), ys.max()):
            check({xkey: float(xv), ykey: float(yv)}, f"corner {xkey} = {xv:g}, {ykey} = {yv:g}")
    return base, (xkey, xs, xfield), (ykey, ys, yfield)


def map_columns(xkey: str, ykey: str, starts: bool = False) -> list:
    """map.csv columns: the swept keys in full, every summary.json key, mse_pa, fault; with ``starts``
    also :data:`START_KEYS`."""
    return [xkey, ykey, *COLUMNS_AFTER_KEYS, *(START_KEYS if starts else ())]


def map_metrics() -> tuple:
    """The map.csv columns a map can show as its heatmap (``drilljax map --metric``)."""
    return tuple(k for k in SUMMARY_KEYS if k != "regime") + ("mse_pa", "start_spread", "twin_spread")


def start_spread(reference, other) -> np.ndarray:
    """How far the window metrics of ``other`` (a batch ``Summary``) are from ``reference``'s, per cell:
    the largest of |d ROP|/|ROP|, |d wob_std|/max(wob_std, 1e-3 WOB) and, for the torsional and axial
    severities, |d severity|/max(severity, 0.01). Shape (cells,)."""
    a, b = reference, other
    rop = np.abs(b.rop_m_s - a.rop_m_s) / np.maximum(np.abs(a.rop_m_s), 1e-300)
    wob = np.abs(b.wob_std_n - a.wob_std_n) / np.maximum(a.wob_std_n, 1e-3 * np.abs(a.wob_n))
    sev = [np.abs(getattr(b, k) - getattr(a, k)) / np.maximum(getattr(a, k), 0.01)
           for k in ("stick_slip_severity", "axial_severity")]
    return np.max(np.stack([rop, wob, *sev]), axis=0)


def settled_motion(spread, twin) -> np.ndarray:
    """``"chaotic"`` where the twin kick moves the metrics by more than :data:`CHAOTIC_TWIN_SPREAD`,
    else ``"coexisting"`` where the starts' spread exceeds :data:`COEXISTING_START_SPREAD`, else
    ``"unique"``; shape (cells,) of str."""
    return np.where(twin > CHAOTIC_TWIN_SPREAD, "chaotic",
                    np.where(spread > COEXISTING_START_SPREAD, "coexisting", "unique"))


def map_grid(frame: pd.DataFrame, metric: str):
    """A map as a grid: (x values, y values, Z) with Z[j, i] the ``metric`` at (x[i], y[j]).

    ``frame`` is what :func:`stability_map` returns or map.csv as read back; its first two
    columns are the swept keys. ``metric`` is any numeric column (``stick_slip_severity``,
    ``rop_m_s``, ``axial_severity``...). Cells not simulated (an interrupted map) are NaN.
    """
    xkey, ykey = frame.columns[0], frame.columns[1]
    if metric not in frame.columns:
        raise KeyError(f"{metric!r} is not a column of the map (columns: {', '.join(frame.columns[2:])})")
    table = frame.pivot_table(index=ykey, columns=xkey, values=metric, aggfunc="first", dropna=False)
    return (table.columns.to_numpy(dtype=float), table.index.to_numpy(dtype=float),
            table.to_numpy(dtype=float))


# --------------------------------------------------------------------------- metrics

def mse_pa(wob_n, tob_nm, omega_rad_s, rop_m_s, radius_m):
    """Teale's mechanical specific energy [Pa]: WOB/A + Omega_o TOB/(A ROP), A = pi a^2.

    WOB [N] and TOB [N m] are the window means at the bit, Omega_o [rad/s] the
    imposed speed, ROP [m/s]. Where ROP <= 0 (no net penetration, or the bit
    backing out) the energy per volume of rock removed is undefined, and NaN is
    returned (an empty cell in map.csv), as for any non-finite input.
    """
    wob, tob, omega, rop, a = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in
                                                    (wob_n, tob_nm, omega_rad_s, rop_m_s, radius_m)))
    area = np.pi * a**2
    with np.errstate(divide="ignore", invalid="ignore"):
        out = wob / area + omega * tob / (area * rop)
    return np.where((rop > 0) & np.isfinite(out), out, np.nan)
