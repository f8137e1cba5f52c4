"""Shared helpers of the thesis-reproduction scripts (experiments/fig4_*.py, fig5_*.py, table4_3.py).

Every script has ``main(argv=None)``, takes ``--quick`` (tiny sizes, for CI) and ``--out DIR``
(default ``results/``), writes its CSV and PNG files there atomically (``drilljax.outputs``) and
records its wall time in ``DIR/runtimes.csv``. Numbers quoted in ``results/README.md`` come
from these CSV files only.
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import datetime as _dt
import math
import time
from pathlib import Path

import drilljax  # noqa: F401  (first: float64 and the XLA flags)
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from drilljax import REGIMES
from drilljax import outputs as dio
from drilljax.config import load_config

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results"
THESIS_DATA = REPO / "data" / "thesis"
SEMANTICS = ("surface", "delay")
LINESTYLES = {"surface": "-", "delay": "--"}
ZORDER = {"surface": 3, "delay": 2}  # surface drawn on top where the two coincide

# Appendix A.1's parameter block (the 20-sim code's own defaults for variant 1): a, zeta,
# epsilon, mu, gamma, n, sigma, l_n, M, J, k, Omega_o, WOB_o. gamma*mu = 1.2*0.75 = 0.9.
APPENDIX_A1 = {
    "bit.radius_m": 0.10795, "bit.blades": 3, "rock.zeta": 1.1, "rock.epsilon_pa": 70e6,
    "rock.gamma_mu": 1.2 * 0.75, "rock.sigma_pa": 9e6, "bit.wearflat_length_m": 3 * 0.0018,
    "string.mass_kg": 40_000.0, "string.inertia_kgm2": 103.8, "string.torsional_stiffness_nm_rad": 470.0,
    "operation.omega_rad_s": 19.0, "operation.wob_n": 60_000.0,
}


# ---------------------------------------------------------------- command line and bookkeeping

def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="tiny sizes (CI): seconds, not minutes")
    p.add_argument("--out", type=Path, default=RESULTS, help="output folder (default: results/)")
    return p


class Run:
    """One script run: output folder, quick flag, timer; ``finish`` records the runtime."""

    def __init__(self, script: str, args):
        self.script = script
        self.quick = bool(args.quick)
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.t0 = time.perf_counter()
        self.written: list[Path] = []

    def csv(self, name: str, frame: pd.DataFrame) -> Path:
        path = dio.write_csv(self.out / name, frame)
        self.written.append(path)
        return path

    def png(self, name: str, fig) -> Path:
        path = dio.save_figure(self.out / name, fig, dpi=150)
        plt.close(fig)
        self.written.append(path)
        return path

    def finish(self) -> float:
        seconds = time.perf_counter() - self.t0
        path = self.out / "runtimes.csv"
        mode = "quick" if self.quick else "full"
        rows = pd.read_csv(path) if path.exists() else pd.DataFrame(
            columns=["script", "mode", "seconds", "finished_utc"])
        rows = rows[~((rows["script"] == self.script) & (rows["mode"] == mode))]
        now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        rows = pd.concat([rows, pd.DataFrame([{"script": self.script, "mode": mode, "seconds": round(seconds, 1),
                                               "finished_utc": now}])], ignore_index=True)
        dio.write_csv(path, rows.sort_values(["script", "mode"]))
        print(f"{self.script}: {mode} run in {seconds:.1f} s; wrote "
              + ", ".join(p.name for p in self.written))
        return seconds


# ---------------------------------------------------------------- configs and batches

def config(preset: str, overrides: dict | None = None):
    """A validated Config from a preset and ``{"section.key": value}`` overrides."""
    return load_config({"preset": preset}, overrides=dict(overrides or {}))


def batched(params, n: int, **fields):
    """``params`` with a leading batch axis of size n; ``fields`` give per-member values."""
    base = jax.tree_util.tree_map(lambda x: jnp.full(n, x, jnp.float64), params)
    return base._replace(**{k: jnp.asarray(np.broadcast_to(np.asarray(v, float), (n,)), jnp.float64)
                            for k, v in fields.items()})


def to_numpy(tree):
    return jax.tree_util.tree_map(lambda x: None if x is None else np.asarray(x), tree,
                                  is_leaf=lambda x: x is None)


def run_batch(cfg, n: int, *, summary_only: bool = False, **fields):
    """Simulate ``n`` members of ``cfg`` (fields varying per member) without raising on faults.

    Returns the batched Trajectory (or (Summary, Fault)) as NumPy arrays. A member that
    faulted (non-finite, or outran its history) keeps its samples up to the fault; its
    summary is then not meaningful and ``summary_rows`` reports the fault time.
    """
    from drilljax import simulate_batch

    params = batched(cfg.params, n, **fields)
    return to_numpy(simulate_batch(params, cfg.settings, summary_only=summary_only, check=False))


def member(tree, i: int):
    """Member i of a batched NumPy tree."""
    return jax.tree_util.tree_map(lambda x: None if x is None else x[i], tree, is_leaf=lambda x: x is None)


SUMMARY_COLUMNS = ("rop_m_s", "depth_of_cut_m", "wob_n", "tob_nm", "omega_min_rad_s", "omega_max_rad_s",
                   "stick_slip_severity", "stick_fraction", "bit_bounce_fraction", "backward_rotation_fraction",
                   "first_stick_time_s")


def summary_row(summary, fault, settings, i: int | None = None) -> dict:
    """SPEC §6 summary of member i (or of a single run) as a flat dict, with the fault time."""
    get = (lambda x: x[i]) if i is not None else (lambda x: x)
    row = {name: float(get(getattr(summary, name))) for name in SUMMARY_COLUMNS}
    row["regime"] = REGIMES[int(get(summary.regime_code))]
    step = int(get(fault.step))
    row["fault_time_s"] = step * settings.dt_s if step >= 0 else math.nan
    if step >= 0:
        row["regime"] = "faulted"
    return row


def window_severity(t, omega, omega0, start, stop) -> float:
    """(max - min)/(2 Omega_o) of the saved Omega samples in [start, stop)."""
    m = (t >= start) & (t < stop) & np.isfinite(omega)
    return float((omega[m].max() - omega[m].min()) / (2 * omega0)) if m.any() else math.nan


def rest_start_evidence(trajectory, blades: int) -> dict:
    """What a rest start does during its held first sector (d = d0 while theta < 2 pi/n).

    Returns the time the hold ends, how far the bit moved meanwhile [m] and the depth of cut
    of the first sample after it [m] (d = n (U - U_prev) against a history of zeros).
    """
    theta, t, u, d = trajectory.theta, trajectory.t, trajectory.u, trajectory.depth_of_cut
    after = np.flatnonzero(theta >= 2 * np.pi / blades)
    if after.size == 0:
        return {"hold_end_s": math.nan, "hold_sink_m": float(u[-1]), "first_free_d_m": math.nan}
    k = int(after[0])
    k1 = min(k + 1, t.size - 1)
    return {"hold_end_s": float(t[k]), "hold_sink_m": float(u[k]), "first_free_d_m": float(d[k1])}


def max_abs_diff(a, b) -> float:
    """max |a - b| over samples (NaN-safe): how far the two depth-of-cut semantics drift apart."""
    return float(np.nanmax(np.abs(np.asarray(a, float) - np.asarray(b, float))))


def pct(ours, thesis):
    """Signed percent difference 100 (ours - thesis)/thesis."""
    ours, thesis = np.asarray(ours, float), np.asarray(thesis, float)
    return 100.0 * (ours - thesis) / thesis


def read_thesis_table(name: str) -> pd.DataFrame:
    return pd.read_csv(THESIS_DATA / name, comment="#")


# ---------------------------------------------------------------- plots

def style():
    """Publication-like defaults: serif text, inward ticks, thin grid, legends without frame boxes."""
    plt.rcParams.update({
        "font.family": "serif", "font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10,
        "legend.fontsize": 8, "xtick.direction": "in", "ytick.direction": "in", "xtick.top": True,
        "ytick.right": True, "axes.grid": True, "grid.alpha": 0.25, "grid.linewidth": 0.5,
        "lines.linewidth": 0.9, "figure.dpi": 100, "savefig.bbox": "tight", "legend.framealpha": 0.85,
        "mathtext.fontset": "dejavuserif",
    })


def panel_label(ax, text: str):
    ax.text(0.01, 0.97, text, transform=ax.transAxes, va="top", ha="left", fontsize=10, fontweight="bold")


def markdown_table(frame: pd.DataFrame, floatfmt: str = ".4g") -> str:
    """A plain GitHub markdown table (printed by scripts so README tables can be checked against the CSVs)."""
    def fmt(v):
        if isinstance(v, (float, np.floating)):
            return "—" if not np.isfinite(v) else format(float(v), floatfmt)
        return str(v)
    lines = ["| " + " | ".join(str(c) for c in frame.columns) + " |",
             "|" + "|".join("---" for _ in frame.columns) + "|"]
    for _, row in frame.iterrows():
        lines.append("| " + " | ".join(fmt(v) for v in row.values) + " |")
    return "\n".join(lines)
