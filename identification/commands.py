"""``drilljax regress`` (SPEC §6): the closed-form regression as a CLI subcommand.

    drilljax regress SUMMARY.csv --config RIG.toml [--out DIR] [--steady-start-s S]

SUMMARY is a drill-off summary CSV or a drill-off time-series manifest (it has a
``file`` column); a manifest is reduced to its steady averages first. The config
gives a (``bit.radius_m``) and l (``bit.wearflat_length_m``). Writes
``regression.json`` and ``regression.png`` to DIR (default ``out``), each
atomically and only after everything has been computed, and prints the
parameters with their standard errors. Data or config errors: the message on
stderr, exit status 2, nothing written.

The main CLI registers it with ``add_regress_command(subparsers)``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

EXIT_USAGE = 2

_UNITS = {"epsilon_pa": "Pa", "zeta": "-", "sigma_pa": "Pa", "gamma_mu": "-", "E0_pa": "Pa", "beta": "-"}


def load_summary_or_manifest(path, *, steady_start_s=None):
    """A summary frame from a drill-off summary CSV or a time-series manifest (by its ``file`` column)."""
    from identification.data import is_series_manifest, load_drilloff_series, load_drilloff_summary

    if is_series_manifest(path):
        return load_drilloff_series(path, steady_start_s=steady_start_s).summary_frame()
    return load_drilloff_summary(path)


def run_regression(summary_path, config, out_dir, *, steady_start_s=None, figure: bool = True):
    """Load, regress and write ``regression.json`` (+ ``regression.png``) under ``out_dir``.

    Args:
      summary_path: drill-off summary CSV or time-series manifest (SPEC §5).
      config: a ``drilljax.config.Config`` or a path to a TOML config (a, l from ``bit``).
      out_dir: output folder, created if needed.
      steady_start_s: for a manifest only, override of the steady start (see
        :func:`identification.data.load_drilloff_series`).
      figure: also write regression.png.

    Returns:
      the :class:`identification.regression.RegressionResult`.

    Raises:
      DataError, ConfigError, RegressionError (all ValueError) before anything is written.
    """
    from drilljax import io
    from drilljax.config import Config, load_config
    from identification.regression import plot_regression, regress

    cfg = config if isinstance(config, Config) else load_config(config)
    frame = load_summary_or_manifest(summary_path, steady_start_s=steady_start_s)
    result = regress(frame, cfg.params.radius_m, cfg.params.wearflat_length_m)
    payload = result.to_json_dict()
    payload["source"] = str(summary_path)
    payload["config"] = str(cfg.source) if cfg.source else None
    png = _render_png(plot_regression(result, frame)) if figure else None
    # Both outputs are complete in memory before the first is written.
    out_dir = Path(out_dir)
    io.write_json(out_dir / "regression.json", payload)
    if png is not None:
        with io.atomic_path(out_dir / "regression.png") as tmp:
            tmp.write_bytes(png)
    return result


def _render_png(fig, dpi: int = 120) -> bytes:
    import io as _io

    import matplotlib.pyplot as plt

    try:
        buffer = _io.BytesIO()
        fig.savefig(buffer, dpi=dpi, bbox_inches="tight", format="png")
        return buffer.getvalue()
    finally:
        plt.close(fig)


def format_table(result) -> str:
    """The parameters ± standard errors as a short text table."""
    rows = [("parameter", "value", "stderr", "rel.", "unit")]
    for name in ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu", "E0_pa", "beta"):
        est = result.parameters[name]
        rel = abs(est.stderr / est.value) if est.value else float("nan")
        rows.append((name, f"{est.value:.6g}", f"{est.stderr:.3g}", f"{rel:.1%}", _UNITS[name]))
    w, t = result.wob_line, result.tob_line
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = ["  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r))
             for r in rows]
    lines.append(f"{result.n_tests} tests; R² WOB-d = {w.r2:.4f}, TOB-d = {t.r2:.4f}")
    lines.extend(f"warning: {note}" for note in result.warnings)
    return "\n".join(lines)


def _cmd_regress(args) -> int:
    from drilljax.config import ConfigError
    from identification.data import DataError, SteadyStateWarning
    from identification.regression import RegressionError

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SteadyStateWarning)
            result = run_regression(args.summary, args.config, args.out, steady_start_s=args.steady_start_s)
    except (DataError, ConfigError, RegressionError) as err:
        print(f"drilljax regress: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_USAGE
    for note in caught:
        print(f"drilljax regress: warning: {note.message}", file=sys.stderr)
    print(f"wrote {Path(args.out) / 'regression.json'}, regression.png")
    print(format_table(result))
    return 0


def add_regress_command(subparsers) -> argparse.ArgumentParser:
    """Register ``regress`` on an argparse subparsers object; returns its parser.

    The handler is set as ``func`` (``args.func(args)`` returns the exit status).
    """
    p = subparsers.add_parser(
        "regress",
        help="bit-rock parameters from drill-off averages (thesis eq. 5.1-5.4)",
        description="OLS on WOB-d and TOB-d, then sigma, gamma_mu, epsilon, zeta (thesis eq. 5.1-5.4) with "
                    "delta-method standard errors. Writes regression.json and regression.png.",
    )
    p.add_argument("summary", metavar="SUMMARY.csv",
                   help="drill-off summary CSV, or a time-series manifest (has a 'file' column), SPEC §5")
    p.add_argument("--config", required=True, metavar="RIG.toml",
                   help="configuration giving the bit radius and wearflat length")
    p.add_argument("--out", default="out", help="output directory (default: out)")
    p.add_argument("--steady-start-s", type=float, default=None, metavar="S",
                   help="manifest only: start of the steady part [s] for every test (default: detected)")
    p.set_defaults(func=_cmd_regress)
    return p
