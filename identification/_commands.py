"""``drilljax regress`` (SPEC §6): the closed-form regression as a CLI subcommand.

    drilljax regress SUMMARY.csv --config RIG.toml [--out DIR] [--steady-start-s S]

SUMMARY is a drill-off summary CSV or a drill-off time-series manifest (it has a
``file`` column); a manifest is reduced to its steady averages first. The config
gives a (``bit.radius_m``) and l (``bit.wearflat_length_m``). Writes
``regression.json`` and ``regression.png`` to DIR (default ``out/regress``), each
atomically and only after everything has been computed, and prints the
parameters with their standard errors. Data or config errors: the message on
stderr, exit status 2, nothing written.

The main CLI registers it with ``add_regress_command(subparsers)``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path

from drilljax.cli import EXIT_FAILED, EXIT_USAGE, FORCE_HELP, QUIET_HELP, whole_number

_UNITS = {"epsilon_pa": "Pa", "zeta": "-", "sigma_pa": "Pa", "gamma_mu": "-", "E0_pa": "Pa", "beta": "-"}


def load_summary_or_manifest(path, *, steady_start_s=None, calibration=None):
    """A summary frame from a drill-off summary CSV or a time-series manifest (by its ``file`` column).

    ``calibration``: the motor-current calibration (``TorqueCalibration``; default Appendix B's).
    """
    from identification.data import TorqueCalibration, is_series_manifest, load_drilloff_series, load_drilloff_summary

    if is_series_manifest(path):
        # regress reduces the records only: the operating point's bhp, flow and tool are optional
        return load_drilloff_series(path, steady_start_s=steady_start_s, require_operating_point=False,
                                    calibration=calibration or TorqueCalibration()).summary_frame()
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
    from drilljax import outputs
    from drilljax.config import Config, load_config
    from identification.data import TorqueCalibration
    from identification.regression import plot_regression, regress

    cfg = config if isinstance(config, Config) else load_config(config)
    frame = load_summary_or_manifest(summary_path, steady_start_s=steady_start_s,
                                     calibration=TorqueCalibration.from_config(cfg))
    result = regress(frame, cfg.params.radius_m, cfg.params.wearflat_length_m)
    payload = result.to_json_dict()
    payload["source"] = str(summary_path)
    payload["config"] = str(cfg.source) if cfg.source else None
    tests = _tests_table(frame)
    payload["tests"] = _records(tests)
    png = _render_png(plot_regression(result, frame)) if figure else None
    # Every output is complete in memory, then written as a set (drilljax.outputs.output_set).
    with outputs.output_set(Path(out_dir)) as tmp:
        outputs.write_json(tmp / "regression.json", payload)
        outputs.write_csv(tmp / "tests.csv", tests)
        if png is not None:
            (tmp / "regression.png").write_bytes(png)
    return result


def _render_png(fig) -> bytes:
    import matplotlib.pyplot as plt

    from drilljax import outputs

    try:
        return outputs.render_figure(fig)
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
    from drilljax.config import ConfigError, load_config
    from identification.data import DataError, SteadyStateWarning, is_series_manifest
    from identification.regression import RegressionError

    try:
        if args.steady_start_s is not None and not is_series_manifest(args.summary):
            raise DataError("--steady-start-s applies to a time-series manifest (the steady part of each record); "
                            "a drill-off summary holds averages already: drop the option", file=args.summary)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SteadyStateWarning)
            config = load_config(args.config, overrides=args.set)
            result = run_regression(args.summary, config, args.out, steady_start_s=args.steady_start_s)
    except (DataError, ConfigError, RegressionError) as err:
        print(f"drilljax regress: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_USAGE
    for note in caught:
        print(f"drilljax regress: warning: {note.message}", file=sys.stderr)
    print(f"wrote {Path(args.out) / 'regression.json'}, regression.png, tests.csv")
    if not args.quiet:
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
    p.add_argument("--out", default="out/regress", help="output directory (default: out/regress)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable), e.g. --set bit.wearflat_length_m=0.005")
    p.add_argument("--steady-start-s", type=float, default=None, metavar="S",
                   help="manifest only: start of the steady part [s] for every test (default: detected)")
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.set_defaults(func=_cmd_regress)
    return p


# ---------------------------------------------------------------- drilljax fit


def plot_fit(result, measured=None):
    """fit.png: every compared feature measured against simulated per test, their relative residuals, the
    drop curves, the loss history and the result.

    ``measured``: the dataset's summary frame (``DrilloffDataset.summary_frame()``); with it the
    tests the fit excluded are drawn too, as hollow red markers.
    """
    import matplotlib.pyplot as plt
    import numpy as np

    if not result.tests:
        return _plot_drop_fit(result)
    means = [("wob_n", "mean WOB [N]", 1.0), ("tob_nm", "mean TOB [N·m]", 1.0), ("rop_m_s", "ROP [mm/s]", 1e3)]
    axial = [("deflection_std_m", "tool deflection spread [µm]", 1e6),
             ("head_vibration_std_m", "head vibration spread [µm]", 1e6),
             ("wob_deflection_rate_cov_n_m_s", "cov(WOB, deflection rate) [N·mm/s]", 1e3)]

    def compared(feat):
        return any(f"measured_{feat}" in row for row in result.tests)

    rows = [[m for m in means if compared(m[0])], [m for m in axial if compared(m[0])]]
    rows = [r for r in rows if r]
    fig, axes = plt.subplots(len(rows) + 1, 3, figsize=(15, 4.2 * (len(rows) + 1) + 1.0), squeeze=False)
    weights = np.asarray([row["applied_weight_n"] for row in result.tests])
    coexisting = np.asarray([row.get("settled_motion") == "coexisting" for row in result.tests])
    excluded = None
    if measured is not None and result.excluded:
        excluded = measured[measured["test_id"].isin(result.excluded)]
    for row_axes, panels in zip(axes, rows, strict=False):
        for ax, (feat, label, scale) in zip(row_axes, panels, strict=False):
            meas = np.asarray([row.get(f"measured_{feat}", np.nan) * scale for row in result.tests])
            sim = np.asarray([row.get(f"simulated_{feat}", np.nan) * scale for row in result.tests])
            # hollow circles and crosses: both stay visible where the fit matches
            ax.plot(weights, meas, "o", mfc="none", mec="k", ms=10, label="measured")
            ax.plot(weights, sim, "x", color="tab:orange", ms=8, mew=2, label="simulated (fitted)")
            if coexisting.any():
                ax.plot(weights[coexisting], meas[coexisting], "s", mfc="none", mec="tab:purple", ms=14,
                        label="another cycle coexists (steady start)")
            if excluded is not None and len(excluded) and feat in excluded:
                ax.plot(excluded["applied_weight_n"], excluded[feat] * scale, "o", mfc="none", mec="tab:red",
                        ms=10, label="excluded (chaotic)")
            for wx, m, row in zip(weights, meas, result.tests, strict=True):
                if np.isfinite(m):
                    ax.annotate(row["test_id"], (wx, m), fontsize=6, xytext=(4, 4), textcoords="offset points")
            ax.set_xlabel("total applied weight [N]")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        for ax in row_axes[len(panels):]:
            ax.axis("off")
    axes[0][0].legend(fontsize=8)
    bottom = axes[-1]
    ax = bottom[0]
    for feat, label, _ in means + axial:
        if not compared(feat):
            continue
        rel = [100 * (row[f"simulated_{feat}"] / row[f"measured_{feat}"] - 1) if f"measured_{feat}" in row
               else np.nan for row in result.tests]
        ax.plot(weights, rel, "o-", ms=4, label=label.split(" [")[0])
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("total applied weight [N]")
    ax.set_ylabel("simulated / measured − 1 [%]")
    ax.set_title("relative residuals at the fit, every compared feature", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _drop_panel(bottom[1], result, "drop tests: circles measured, lines fitted")
    _loss_panel(bottom[2], result)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.text(0.01, 0.005, _result_text(result), family="monospace", fontsize=8, va="bottom")
    return fig


def _plot_drop_fit(result):
    """fit.png of a drop-only fit: the drop curves, the loss history and the result."""
    import matplotlib.pyplot as plt

    fig, (ax, loss) = plt.subplots(1, 2, figsize=(13, 5.4), gridspec_kw={"width_ratios": [1.4, 1]})
    _drop_panel(ax, result, "drop tests: circles measured, lines fitted (no drill-off tests)")
    _loss_panel(loss, result)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.text(0.01, 0.005, _result_text(result), family="monospace", fontsize=8, va="bottom")
    return fig


def _drop_panel(ax, result, title: str):
    """The drop curves, measured (dots) and fitted (lines) [mm against s]; a note when there are none."""
    import numpy as np

    for curve in result.drop_curves:
        t = np.asarray(curve["time_s"])
        measured, simulated = np.asarray(curve["measured_m"]) * 1e3, np.asarray(curve["simulated_m"]) * 1e3
        rms_um = 1e3 * float(np.sqrt(np.mean((simulated - measured) ** 2)))
        # thinned hollow markers under the fitted line: both stay visible where they agree
        every = max(1, len(t) // 40)
        line, = ax.plot(t[::every], measured[::every], "o", mfc="none", ms=5, mew=0.8, zorder=2,
                        label=f"{curve['test_id']} ({curve['kind']}), RMS residual {rms_um:.3g} µm")
        ax.plot(t, simulated, "-", color=line.get_color(), lw=1.6, zorder=3)
    ax.set_xlabel("time since release [s]")
    ax.set_ylabel("position [mm]")
    ax.set_title(title, fontsize=10)
    if result.drop_curves:
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    else:
        ax.axis("off")
        ax.text(0.5, 0.5, "no drop tests given", ha="center", va="center", transform=ax.transAxes)


def _result_text(result) -> str:
    """The parameters, convergence and exclusions, a few lines for the figure's foot."""
    items = [f"{k}: {v['value']:.5g} ± {v['stderr']:.2g}" for k, v in result.parameters.items()]
    lines = ["   ".join(items[i:i + 4]) for i in range(0, len(items), 4)]
    status = ("converged" if result.converged else "NOT converged") + f" after {result.iterations} iterations"
    if result.excluded:
        status += f"; excluded: {', '.join(result.excluded)}"
    if result.rough_tests:
        status += f"; NOT RELIABLE: rough tests {', '.join(result.rough_tests)}"
    return "\n".join(lines + [status])


def _loss_panel(ax, result):
    """The loss at every accepted point, one line per scale of the sigmas (pass 1; re-estimated after)."""
    import numpy as np
    from matplotlib.ticker import MaxNLocator

    history = np.asarray(result.loss_history, float)
    split = result.second_pass_start if 0 < result.second_pass_start < len(history) else len(history)
    # the loss is not comparable across the sigma re-estimate: two lines
    ax.semilogy(np.arange(split), history[:split], "o-", ms=3, color="tab:blue", label="pass 1 (initial sigmas)")
    if split < len(history):
        ax.semilogy(np.arange(split, len(history)), history[split:], "s-", ms=3, color="tab:orange",
                    label="later passes (sigmas re-estimated)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("accepted iteration")
    ax.set_ylabel("loss ½Σr² (residuals in sigmas)")
    ax.set_title("loss history", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3, which="both")


def _tests_table(frame, fit_rows=None, excluded=(), reasons=None):
    """Per test: the steady window, the reduced (measured) averages and, for a fit, the simulated ones,
    whether the fit excluded the test and why."""
    import pandas as pd

    table = frame.copy()
    if fit_rows:
        sim = pd.DataFrame(fit_rows).drop(columns=["applied_weight_n"], errors="ignore")
        table = table.merge(sim, on="test_id", how="left")
        table["excluded"] = table["test_id"].isin(list(excluded))
        table["excluded_reason"] = [(reasons or {}).get(t, "") for t in table["test_id"]]
    return table


def _records(table) -> list:
    import math

    out = []
    for row in table.to_dict(orient="records"):
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()})
    return out


def _fitted_comments(result, cfg, dataset) -> list:
    from identification.fitting import median_test

    lines = ["drilljax fit: the rig config with the fitted parameters ("
             + ", ".join(result.free) + "); a valid CONFIG for drilljax simulate"]
    test = median_test(list(dataset) if dataset is not None else [])
    if test is not None:
        lines.append(f"[operation]: the operating point of test {test.test_id}, the median of the "
                     f"{len(dataset)} drill-off tests by applied weight "
                     f"({test.applied_weight_n:g} N, {test.imposed_omega_rad_s:g} rad/s)")
        lines.append("the fit simulated each test from its record's state; drilljax simulate starts from steady "
                     "drilling plus a kick and settles for several seconds: to compare with a test, run 10 s "
                     "or more and read the window after 6 s "
                     "(--set numerics.duration_s=12 --set analysis.window_start_s=6)")
    return lines


def run_fit(config, drilloff=None, drop=None, out_dir="out", *, free=None, steady_start_s=None,
            settle_s=None, progress=True, options=None):
    """Load the data, start from the regression, fit, and write fit.json, fitted.toml, fit.png.

    ``options``: a ``FitOptions`` (default: the defaults; ``settle_s``, if given, selects the steady
    start, ``FitOptions.start = "steady"``, settled for that long).

    Returns (FitResult, RegressionResult or None).
    """
    from drilljax import outputs
    from drilljax.config import Config, load_config
    from identification.data import TorqueCalibration, load_drilloff_series, load_drop_tests
    from identification.fitting import FitOptions, fit
    from identification.regression import RegressionError, regress

    cfg = config if isinstance(config, Config) else load_config(config)
    dataset = (load_drilloff_series(drilloff, steady_start_s=steady_start_s,
                                    calibration=TorqueCalibration.from_config(cfg)) if drilloff else None)
    drops = load_drop_tests(drop) if drop else None
    start, reg, start_note = {}, None, None
    if dataset is not None and len(dataset) >= 3:
        try:
            reg = regress(dataset.summary_frame(), cfg.params.radius_m, cfg.params.wearflat_length_m)
            start = {k: reg.parameters[k].value for k in ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu")}
        except RegressionError as err:
            # Chattering or bouncing tests can bend the averages' lines (the rigid tool above ~1700 N):
            # the fit then starts from the config's rock and excludes the chaotic tests itself.
            start_note = f"the regression refused the averages ({err}); the fit starts from the config's rock"
            if progress:
                print(f"warning: {start_note}")
    options = options or FitOptions()
    if settle_s is not None:  # settling is the steady start's (a record start needs none)
        options = dataclasses.replace(options, settle_s=settle_s, start="steady")
    try:
        result = fit(cfg, dataset, drops, free=free, start=start, options=options, progress=progress)
    except KeyboardInterrupt as err:
        partial = getattr(err, "partial_fit", None)
        if partial is not None:
            _write_partial_fit(partial, cfg, Path(out_dir))
        else:
            print("drilljax fit: interrupted before the first pass reached a point (the start and the twin runs): "
                  "no fit.json was written", file=sys.stderr)
        raise
    if start_note:
        result.warnings.insert(0, start_note)
    payload = result.to_json_dict()
    payload["regression_start"] = {k: v for k, v in start.items()}
    measured = dataset.summary_frame() if dataset is not None else None
    tests = (_tests_table(measured, result.tests, result.excluded, result.exclusions) if measured is not None
             else None)
    if tests is not None:
        payload["tests"] = _records(tests)
    png = _render_png(plot_fit(result, measured))
    toml = result.fitted_config.to_user_toml(_fitted_comments(result, cfg, dataset))
    with outputs.output_set(Path(out_dir)) as tmp:  # all of them or none
        outputs.write_json(tmp / "fit.json", payload)
        outputs.write_text(tmp / "fitted.toml", toml)
        (tmp / "fit.png").write_bytes(png)
        if tests is not None:
            outputs.write_csv(tmp / "tests.csv", tests)
    return result, reg


def parse_free(text):
    """``--free``'s names: None where not given; refused where empty or a name repeats (FitError)."""
    from identification.fitting import FIT_PARAMETERS, FitError

    if text is None:
        return None
    names = [f.strip() for f in text.split(",")]
    if not any(names) or not all(names):
        raise FitError(f"--free {text!r}: give comma-separated names among {', '.join(FIT_PARAMETERS)}, with none "
                       "empty (leave --free out for what the data inform)")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise FitError(f"--free {text!r}: {', '.join(repeated)} given more than once")
    unknown = [n for n in names if n not in FIT_PARAMETERS]
    if unknown:  # before any data are read
        import difflib

        hints = []
        for name in unknown:
            close = difflib.get_close_matches(name, FIT_PARAMETERS, n=1, cutoff=0.5)
            close = close or [p for p in FIT_PARAMETERS if p.startswith(name)][:1]
            hints.append(f"{name!r}" + (f" (did you mean {close[0]}?)" if close else ""))
        raise FitError(f"--free {text!r}: unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(hints)}; "
                       f"the fit's parameters are {', '.join(FIT_PARAMETERS)}")
    return tuple(names)


def run_summary_fit(config, summary, out_dir="out", *, free, progress=True, options=None):
    """Load a drill-off summary, fit ``free`` to its means (``fit_summary``), and write fit.json, fitted.toml,
    fit.png and tests.csv (all or none). Returns the ``FitResult``."""
    import pandas as pd

    from drilljax import outputs
    from drilljax.config import Config, load_config
    from identification._summary_fit import SummaryOptions, fit_summary
    from identification.data import load_drilloff_summary

    cfg = config if isinstance(config, Config) else load_config(config)
    frame = load_drilloff_summary(summary, for_fit=True)
    result = fit_summary(cfg, frame, free=free, options=options or SummaryOptions(), progress=progress)
    payload = result.to_json_dict()
    payload["source"] = str(summary)
    tests = pd.DataFrame(result.tests)
    tests["excluded_reason"] = [result.exclusions.get(t, "") for t in tests["test_id"]]
    payload["tests"] = _records(tests)
    png = _render_png(plot_fit(result))
    toml = result.fitted_config.to_user_toml([
        "drilljax fit --summary: the rig config with the fitted parameters (" + ", ".join(result.free)
        + "); a valid CONFIG for drilljax simulate", "[operation]: the operating point of the test of median "
        f"applied weight of {summary}"])
    with outputs.output_set(Path(out_dir)) as tmp:  # all of them or none
        outputs.write_json(tmp / "fit.json", payload)
        outputs.write_text(tmp / "fitted.toml", toml)
        (tmp / "fit.png").write_bytes(png)
        outputs.write_csv(tmp / "tests.csv", tests)
    return result


def _write_partial_fit(result, cfg, out_dir: Path) -> None:
    """An interrupted fit's best point so far as its own set (fit.json marked ``converged: false`` with the
    reason, fitted.toml): quick, so that the signal's exit is not held up."""
    from drilljax import outputs

    payload = {**result.to_json_dict(), "interrupted": True}
    toml = result.fitted_config.to_user_toml(["drilljax fit, INTERRUPTED: the best point so far, not an optimum ("
                                              + ", ".join(result.free) + ")"])
    with outputs.output_set(out_dir) as tmp:
        outputs.write_json(tmp / "fit.json", payload)
        outputs.write_text(tmp / "fitted.toml", toml)
    print(f"drilljax fit: the best point so far was written to {out_dir / 'fit.json'} and fitted.toml "
          "(converged: false, no standard errors)", file=sys.stderr)


def _cmd_fit(args) -> int:
    from drilljax.config import ConfigError, load_config
    from identification.data import DataError
    from identification.fitting import FitError

    try:
        free = parse_free(args.free)
        if args.summary is not None:
            clash = [name for name, value in (("--drilloff", args.drilloff), ("--drop", args.drop),
                                              ("--steady-start-s", args.steady_start_s)) if value is not None]
            if clash:
                raise FitError(f"{', '.join(clash)} cannot go with --summary: a fit from averages simulates each "
                               "summary row from drilljax's steady start (docs/identification.md)")
        elif args.window_s is not None:
            raise FitError("--window-s applies to --summary (a time-series fit compares each record's own steady "
                           "window)")
        if args.summary is not None:
            if free is None:
                raise FitError("--summary needs --free: name the parameters the means should determine, e.g. "
                               "--free tool_stiffness_n_m,tool_damping_ns_m")
        config = load_config(args.config, overrides=args.set)
        note = config.inheritance_note()
        if note and not args.quiet:
            print(note)
        if args.summary is not None:
            from identification._summary_fit import SummaryOptions

            options = SummaryOptions()
            options = dataclasses.replace(options, **{k: v for k, v in (("settle_s", args.settle_s),
                                                                        ("window_s", args.window_s)) if v is not None})
            result = run_summary_fit(config, args.summary, args.out, free=free, progress=not args.quiet,
                                     options=options)
        else:
            from identification.fitting import FitOptions

            steer = {k: v for k, v in (("max_iterations", args.max_iterations), ("time_limit_s", args.time_limit))
                     if v is not None}
            result, _ = run_fit(config, args.drilloff, args.drop, args.out, free=free,
                                steady_start_s=args.steady_start_s, settle_s=args.settle_s,
                                progress=not args.quiet, options=FitOptions(**steer))
    except (DataError, ConfigError, FitError) as err:
        print(f"drilljax fit: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {Path(args.out) / 'fit.json'}, fitted.toml, fit.png"
          + ("" if result.converged else " (NOT converged: see fit.json's warnings)"))
    if args.quiet:  # --quiet everywhere: no progress, no tables, the files and this line
        return 0
    for name, est in result.parameters.items():
        print(f"  {name:<22} {est['value']:.6g} ± {est['stderr']:.3g}   (start {est['start']:.6g})")
    print("  converged" if result.converged else "  NOT converged")
    if result.rough_tests:
        print(f"  NOT RELIABLE: tests {', '.join(result.rough_tests)} are rough in the parameters (see warnings)")
    for note in result.warnings:
        print(f"  warning: {note}")
    return 0


def _non_negative_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number of seconds >= 0")
    return value


def _positive_int(text: str) -> int:
    return whole_number(text, 1)


def _seed(text: str) -> int:
    """``--seed``: numpy's generators take no negative seed."""
    return whole_number(text, 0)


def _positive_seconds(text: str) -> float:
    value = _non_negative_seconds(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a positive number of seconds")
    return value


def add_fit_command(subparsers) -> argparse.ArgumentParser:
    from identification.fitting import FIT_PARAMETERS

    p = subparsers.add_parser("fit", help="fit rock and rig parameters through the simulator",
                              description="Joint least squares over drill-off and drop tests with the "
                                          "variant-2 model; writes fit.json, fitted.toml and fit.png.")
    p.add_argument("--drilloff", metavar="MANIFEST.csv", help="drill-off time-series manifest (SPEC §5)")
    p.add_argument("--summary", metavar="SUMMARY.csv",
                   help="drill-off summary (averages only, SPEC §5) with applied_weight_n and omega_rad_s per "
                        "test: fit its means (ROP or d, WOB, TOB) through the simulator; needs --free")
    p.add_argument("--drop", metavar="MANIFEST.csv", help="drop-test manifest (SPEC §5)")
    p.add_argument("--config", required=True, metavar="RIG.toml", help="rig configuration (variant 2)")
    p.add_argument("--free", metavar="NAMES",
                   help=f"comma-separated parameters to fit, among {', '.join(FIT_PARAMETERS)} "
                        "(default: what the data inform)")
    p.add_argument("--out", default="out/fit", help="output directory (default: out/fit)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--steady-start-s", type=float, default=None, metavar="S",
                   help="start of the steady part [s] for every test (default: detected)")
    p.add_argument("--settle-s", type=_non_negative_seconds, default=None, metavar="S",
                   help="simulate every test from drilljax's steady start, settled for S seconds before "
                        "the compared stretch, instead of from its record's measured state (the default; "
                        "docs/identification.md); 0 only for data simulated from drilljax's own start. With "
                        "--summary: the settling before each test's means (default 6 s)")
    p.add_argument("--max-iterations", type=_positive_int, default=None, metavar="N",
                   help="Levenberg-Marquardt steps per pass at most (default 40); a pass that reaches it is "
                        "reported not converged")
    p.add_argument("--time-limit", type=_positive_seconds, default=None, metavar="S",
                   help="wall-clock seconds for the whole fit: past it no further step is tried and the point "
                        "reached is written, marked not converged (default: no limit). Ctrl-C writes the best "
                        "point so far too")
    p.add_argument("--window-s", type=_positive_seconds, default=None, metavar="S",
                   help="with --summary: each test's means over S seconds after --settle-s (defaults 4 and 6 s)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable), e.g. --set numerics.dt_s=5e-6")
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.set_defaults(func=_cmd_fit)
    return p


# ---------------------------------------------------------------- drilljax synth


def _cmd_synth(args) -> int:
    import numpy as np

    from drilljax import SimulationError
    from drilljax.config import ConfigError, load_config
    from identification.data import MIN_SAMPLES
    from identification.synthetic import SAMPLE_RATE_HZ, make_lab_dataset

    try:
        cfg = load_config(args.config, overrides=args.set)
        lo, hi, n = args.weights.split(":")
        weights = np.linspace(float(lo), float(hi), int(n))
        if int(n) < 1 or not np.all(np.isfinite(weights)):
            raise ValueError
    except ConfigError as err:
        print(f"drilljax synth: {err}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError:
        print(f"drilljax synth: --weights must be LO:HI:N with N >= 1 tests, got {args.weights!r}", file=sys.stderr)
        return EXIT_USAGE
    shortest = 4 * MIN_SAMPLES / SAMPLE_RATE_HZ  # the loader needs MIN_SAMPLES in a steady part
    if not args.duration >= shortest:
        print(f"drilljax synth: --duration {args.duration:g} s is too short: the records need at least "
              f"{shortest:g} s ({4 * MIN_SAMPLES} samples at {SAMPLE_RATE_HZ:g} Hz) for the loaders to read them",
              file=sys.stderr)
        return EXIT_USAGE
    try:
        make_lab_dataset(cfg, args.out, applied_weights_n=weights, duration_s=args.duration, seed=args.seed,
                         progress=not args.quiet)
    except SimulationError as err:
        print(f"drilljax synth: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_FAILED
    except (ValueError, ConfigError) as err:
        print(f"drilljax synth: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {args.out}/drilloff.csv ({len(weights)} tests), drops.csv, truth.json, rig.toml")
    return 0


def add_synth_command(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("synth", help="a synthetic lab dataset in the SPEC §5 formats",
                              description="Simulate the lab rig with the config's (true) parameters over a "
                                          "range of applied weights, sample at 1000 Hz, add sensor noise "
                                          "and rotor unbalance, and write drill-off and drop-test files "
                                          "(the drops fall under the rig's own weight, rig.weight_top_n, "
                                          "not the applied weights).")
    p.add_argument("--config", required=True, metavar="RIG.toml", help="variant-2 config with the true parameters")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key of the true rig (repeatable), e.g. --set rock.epsilon_pa=6e7")
    p.add_argument("--weights", default="1300:2300:6", metavar="LO:HI:N",
                   help="applied weights [N]: N drill-off tests from LO to HI (default: 1300:2300:6)")
    p.add_argument("--duration", type=float, default=4.0, metavar="S",
                   help="record length per drill-off test [s] (default: 4)")
    p.add_argument("--seed", type=_seed, default=0, metavar="N",
                   help="seed of the sensor noise and the rotor unbalance phases: the same seed writes the "
                        "same files (default: 0)")
    p.add_argument("--out", default="synthetic", metavar="DIR",
                   help="output folder of the dataset (default: synthetic); a folder holding another "
                        "command's outputs is refused (see --force)")
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    p.set_defaults(func=_cmd_synth)
    return p


# ------------------------------------------------------------------ drilljax's plugin hooks (pyproject.toml)

DEMO_DATA = Path(__file__).resolve().parents[1] / "data" / "examples"


def register(subparsers) -> None:
    """Add regress, fit, synth and cuttings to the ``drilljax`` command line (entry point
    ``drilljax.commands``)."""
    from identification._cuttings_command import add_cuttings_command  # SPEC §7; heavy imports stay in its handler

    add_regress_command(subparsers)
    add_fit_command(subparsers)
    add_synth_command(subparsers)
    add_cuttings_command(subparsers)


def demo_stage(out: Path, quiet: bool, quick: bool = False) -> None:
    """Regress and fit the shipped lab-like dataset; print truth, regression and fit side by side.

    ``quick``: the drill-off regression and a fit of the drop tests alone (R_rp, R_seal: seconds);
    the full demo fits every parameter the data inform through the simulator (the fit alone: about
    2.5 minutes on 2 cores, as the README's Quickstart states). Registered as the ``drilljax.demo``
    entry point: ``drilljax demo`` calls it.
    """
    import json
    import warnings

    from drilljax.config import load_config

    if not (DEMO_DATA / "drilloff.csv").exists():
        print(f"\n(no shipped dataset at {DEMO_DATA}; skipping identification)")
        return
    rig = load_config(DEMO_DATA / "rig.toml")
    truth = json.loads((DEMO_DATA / "truth.json").read_text())["parameters"]
    print(f"\n== Identification on {DEMO_DATA} (lab-like data from an independent reference: the truth is known)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reg = run_regression(DEMO_DATA / "drilloff.csv", rig, out / "regress")
        if quick:
            print("  (--quick: the drop tests alone; the full demo also fits the drill-off tests "
                  "through the simulator)")
            fitted, _ = run_fit(rig, None, DEMO_DATA / "drops.csv", out / "fit", progress=False)
        else:
            fitted, _ = run_fit(rig, DEMO_DATA / "drilloff.csv", DEMO_DATA / "drops.csv", out / "fit",
                                progress=not quiet)
    print(f"  {'parameter':<20} {'true':>12} {'regression':>12} {'fit':>12} {'fit stderr':>11}")
    rock = [n for n in ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu") if n in reg.parameters]
    for name in dict.fromkeys([*rock, *fitted.parameters]):
        r = reg.parameters[name].value if name in reg.parameters else float("nan")
        est = fitted.parameters.get(name, {"value": float("nan"), "stderr": float("nan")})
        print(f"  {name:<20} {truth[name]:>12.6g} {r:>12.6g} {est['value']:>12.6g} {est['stderr']:>11.3g}")
    print("  fit converged" if fitted.converged else "  fit NOT converged")
    if fitted.rough_tests:
        print(f"  fit NOT RELIABLE: tests {', '.join(fitted.rough_tests)} are rough in the parameters "
              f"(see {out / 'fit'}/fit.json warnings)")
    if not quick:
        for name in ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu"):
            print(f"  {name}: regression {100 * (reg.parameters[name].value / truth[name] - 1):+.2f} %, fit "
                  f"{100 * (fitted.parameters[name]['value'] / truth[name] - 1):+.2f} % from the truth")
    print(f"  wrote {out / 'regress'}/regression.*, {out / 'fit'}/fit.json, fitted.toml, fit.png")
