"""Identification on independent lab-like data: regression and the default ``drilljax fit`` (issue 11).

The data are made as a real rig would make them, by nothing the fit shares:

* the lab rig integrated by ``experiments.lab_reference`` (an independent numba explicit
  Euler, not drilljax's integrator) at a converged step, dt = 2.5e-7 s (the statistics
  change by ~1e-5 relative between 1e-7 and 5e-8 s);
* its ``"lab"`` start (d0 without the rig friction) with a seeded random kick of
  0.5-3 % (random sign), so every record begins with a transient of a few seconds;
* 6 drill-off tests of 12 s per draw at weights spanning the tool's usable range;
  4 drop tests (2 head, 2 string) under the rig's own weight W_top = 362.47 N (SPEC §5),
  written with the manifest column ``weight_n``;
* SPEC §5 files sampled at 1 kHz with the sensor model of ``identification.synthetic``
  (its ``SensorNoise`` levels and the Appendix B torque calibration, imported, not
  copied): interval-averaged WOB and motor current, load-cell, current, speed,
  position and laser noise, the rotor unbalance at 1x-3x Omega on the positions and
  a random constant offset on the positions.

Each draw (seed) has its own true parameters: the rock 5-10 % off Table 5.1 (random
sign per parameter), R_rp and R_seal 5-10 % off the preset's; the tool constants are
the tool's truth below. The rig config a lab user would give (``rig.toml`` in each
draw's folder) is the preset with the tool constants the lab has on paper, never the
truth:

=============  ===========================  =================================================
tool           truth (k_s, R_d)             the user's config
=============  ===========================  =================================================
rigid          3e7 N/m, 2500 N s/m          lab-rigid (the same stand-in; not fitted)
double-strong  600 kN/m, 2200 N s/m         lab-double-strong (Table 5.2: 662 429 N/m, 2500)
soft-150kN/m   150 kN/m, 1500 N s/m         custom 165 kN/m (a nominal 10 % off), 2500
=============  ===========================  =================================================

Each draw is then identified twice, as a lab user would:

* the closed-form regression (``identification.regression.regress``) on the loaders'
  steady summaries;
* the default fit: what ``drilljax fit --drilloff drilloff.csv --drop drops.csv
  --config rig.toml`` does (``identification.run_fit``), every parameter the
  default frees free, no numerics given.

Writes, under ``--out`` (default results/):

* ``identification_study.csv``: one row per tool x draw x fitted parameter: truth,
  regression (rock only), fit, fit stderr (the larger of the Gauss-Newton and the jackknife
  one), errors in %, error/SE, covered (|error| <= 2 SE), the same for the Gauss-Newton SE alone,
  refusal and its reason, fit wall time;
* ``identification_study.md``: the summary (also printed): per tool the median and max
  |error| of regression and fit, the coverage of the fit's standard errors, refusals, times;
  and per tool and parameter;
* ``identification_study_data/<tool>/seed_<n>/``: each draw's dataset (drilloff.csv,
  drilloff/*.csv, drops.csv, drops/*.csv, truth.json, rig.toml) and the fit's outputs
  (fit/fit.json, fitted.toml, fit.png) or fit/refused.txt. Regenerable, large: not committed.

With several ``--seeds`` the table is also written as ``identification_study_seeds.csv``
(the name the CI test of the previous version reads).

    python experiments/identification_study.py [--quick] [--tools T1,T2] [--seeds 1,2,3,4,5] [--out results]

``--quick``: one tool (double-strong), one draw, 3 tests of 2 s at dt 1e-6 s, one iteration (numbers not
meaningful; CI).
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import dataclasses
import json
import math
import sys
import time
import traceback
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

import drilljax
import drilljax.outputs as dio
from experiments.lab_reference import reference_drop, reference_run
from identification.data import TorqueCalibration, load_drilloff_series
from identification.fitting import FitOptions
from identification.regression import regress
from identification.synthetic import SAMPLE_RATE_HZ, SensorNoise

ROCK = ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu")
RIG_FRICTION = ("rack_pinion_ns_m", "seal_ns_m")
DROP_KINDS = ("head", "head", "string", "string")
DROP_DURATION_S = 0.5

TOOLS = {
    # The rigid tool's bit chatters at ~300 Hz; above ~1700 N it bounces chaotically, so its tests stop there.
    "rigid": {"preset": "lab-rigid", "user": {}, "truth": {}, "weights": (1150.0, 1700.0)},
    "double-strong": {"preset": "lab-double-strong", "user": {},
                      "truth": {"rig.tool": "custom", "rig.tool_stiffness_n_m": 600e3,
                                "rig.tool_damping_ns_m": 2200.0},
                      "weights": (1300.0, 2300.0)},
    "soft-150kN/m": {"preset": "lab-double-strong",
                     "user": {"rig.tool": "custom", "rig.tool_stiffness_n_m": 165e3, "rig.tool_damping_ns_m": 2500.0},
                     "truth": {"rig.tool": "custom", "rig.tool_stiffness_n_m": 150e3,
                               "rig.tool_damping_ns_m": 1500.0},
                     "weights": (1300.0, 2300.0)},
}

FULL = {"n_tests": 6, "duration_s": 12.0, "dt_s": 2.5e-7, "seeds": (1, 2, 3, 4, 5), "fit_options": None}
# --quick: the fit's Levenberg-Marquardt passes stop after one iteration each (an 8-parameter fit of
# 4 s records takes ~35 iterations, minutes): CI checks the pipeline, not the numbers.
# The quick fit also compares from t = 0 (settle_s 0): 2 s records have no settled part.
QUICK = {"n_tests": 3, "duration_s": 2.0, "dt_s": 1e-6, "seeds": (1,), "fit_options": "quick"}


# ---------------------------------------------------------------- the data

def _off(rng, low=0.05, high=0.10) -> float:
    """A factor 1 +- u, u uniform in [low, high], random sign."""
    return 1.0 + float(rng.choice([-1.0, 1.0]) * rng.uniform(low, high))


def true_config(tool: str, seed: int):
    """The draw's true Config: the rock 5-10 % off Table 5.1, R_rp and R_seal 5-10 % off the preset's."""
    spec = TOOLS[tool]
    base = drilljax.load_config({"preset": spec["preset"]})
    rng = np.random.default_rng([seed, 5101])  # the same rock for a seed on every tool
    p = base.params
    over = {f"rock.{k}": float(getattr(p, k)) * _off(rng) for k in ROCK}
    over.update({f"rig.{k}": float(getattr(p, k)) * _off(rng) for k in RIG_FRICTION})
    return base.replace({**over, **spec["truth"]})


def user_config(tool: str):
    """The rig config a lab user gives ``drilljax fit``: the preset, the tool constants on paper."""
    spec = TOOLS[tool]
    return drilljax.load_config({"preset": spec["preset"]}, overrides=dict(spec["user"]))


def _reference_params(cfg, weight: float) -> dict:
    p = dict(cfg.params._asdict())
    p["applied_weight_n"] = float(weight)
    p["blades"] = int(cfg.settings.blades)
    return p


def _sensors(raw: dict, omega0: float, rng, noise: SensorNoise, calibration: TorqueCalibration) -> pd.DataFrame:
    """What the DAQ records of one reference run (identification.synthetic's sensor model)."""
    t = raw["time_s"]
    n = t.size
    unbalance = sum(a * np.sin((k + 1) * omega0 * t + rng.uniform(0, 2 * np.pi))
                    for k, a in enumerate(noise.unbalance_m))
    offset = rng.uniform(0.02, 0.30)  # the position transducer's zero is anywhere
    head = raw["head_position_m"] + offset + unbalance + rng.normal(0, noise.head_position_m, n)
    deflection = raw["tool_deflection_m"] + rng.normal(0, noise.tool_deflection_m, n)
    current = calibration.current_rms(raw["tob_nm"], raw["omega_rad_s"]) + rng.normal(0, noise.motor_current_a, n)
    return pd.DataFrame({
        "time_s": t,
        "wob_n": raw["wob_n"] + rng.normal(0, noise.load_cell_n, n),
        "omega_rad_s": raw["omega_rad_s"] + rng.normal(0, noise.speed_rad_s, n),
        "bit_position_m": head - deflection,  # as the rig derives it
        "motor_current_a": current,
        "head_position_m": head,
        "tool_deflection_m": deflection,
    })


def _seed_int(*parts) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


def reference_drilloff(truth, weight: float, *, dt_s: float, duration_s: float, seed: int) -> dict:
    """One drill-off test of the Config ``truth`` at ``weight`` [N] by the reference.

    The ``"lab"`` start with the random kick drawn from ``seed``, sampled at 1 kHz
    (numba, GIL released: runs in a thread).
    """
    return reference_run(_reference_params(truth, weight), dt_s=dt_s, duration_s=duration_s,
                         window_start_s=0.5 * duration_s, start="lab", seed=seed,
                         sample_every_s=1.0 / SAMPLE_RATE_HZ)


def drilloff_job(tool: str, seed: int, i: int, weight: float, size: dict) -> dict:
    """One drill-off test of a study draw by the reference (runs in a thread)."""
    return reference_drilloff(true_config(tool, seed), weight, dt_s=size["dt_s"], duration_s=size["duration_s"],
                              seed=_seed_int(seed, 7, i, list(TOOLS).index(tool)))


def simulate_lab_data(truth, weights, kick_seeds, rng, *, dt_s: float, duration_s: float, tool_label: str,
                      pool, noise: SensorNoise = SensorNoise(),
                      calibration: TorqueCalibration = TorqueCalibration(), drop_kinds=DROP_KINDS) -> dict:
    """A lab dataset of the Config ``truth`` by the reference, in memory, as the DAQ records it.

    One drill-off test per ``weights`` [N], each from the ``"lab"`` start with the kick of
    its ``kick_seeds`` entry, run in ``pool``; the drops (``drop_kinds``) fall under the
    rig's own weight ``rig.weight_top_n`` (SPEC §5). ``rng`` (a NumPy Generator) draws the
    sensor noise, the unbalance phases and the position offsets, test by test, then the
    drops'. Returns ``files`` ({relative name: DataFrame}), the manifests ``manifest``
    and ``drops`` (lists of rows), ``tests`` (per test: kick, start, reference time and
    late-half statistics) and ``drop_weights_n``.
    """
    weights = [float(w) for w in weights]
    futures = [pool.submit(reference_drilloff, truth, w, dt_s=dt_s, duration_s=duration_s, seed=s)
               for w, s in zip(weights, kick_seeds, strict=True)]
    p = truth.params
    omega0 = float(p.omega_rad_s)
    manifest, files, runs = [], {}, []
    for i, (w, fut) in enumerate(zip(weights, futures, strict=True)):
        out = fut.result()
        name = f"drilloff/test_{i + 1:02d}.csv"
        files[name] = _sensors(out["samples"], omega0, rng, noise, calibration)
        manifest.append({"test_id": f"T{i + 1:02d}", "file": name, "applied_weight_n": w,
                         "omega_rad_s": omega0, "bhp_psi": float(p.bhp_psi), "flow_gpm": float(p.flow_gpm),
                         "tool": tool_label})
        runs.append({"test_id": f"T{i + 1:02d}", "applied_weight_n": w, "kick": out["kick"],
                     "d0_m": out["d0_m"], "v0_m_s": out["v0_m_s"], "reference_wall_s": out["wall_s"],
                     "late_half_rop_m_s": out["rop_m_s"], "late_half_wob_n": out["wob_n"],
                     "late_half_tob_nm": out["tob_nm"], "v_min_m_s": out["v_min"]})
    drops = []
    w_top = float(p.weight_top_n)  # the rig's own weight (SPEC §5), never the applied weight
    for j, kind in enumerate(drop_kinds):
        t, pos = reference_drop(_reference_params(truth, p.applied_weight_n), kind, dt_s=dt_s,
                                duration_s=DROP_DURATION_S, weight_top_n=w_top,
                                sample_every_s=1.0 / SAMPLE_RATE_HZ)
        pos = pos + rng.normal(0, noise.drop_position_m, t.size)
        pos[0] = 0.0  # "0 at release"
        name = f"drops/drop_{j + 1:02d}.csv"
        files[name] = pd.DataFrame({"time_s": t, "position_m": pos})
        drops.append({"test_id": f"D{j + 1:02d}", "file": name, "kind": kind, "weight_n": w_top})
    return {"files": files, "manifest": manifest, "drops": drops, "tests": runs,
            "drop_weights_n": [w_top] * len(drop_kinds)}


def write_lab_data(folder: Path, data: dict, record: dict, decimals: dict | None = None) -> None:
    """Write ``simulate_lab_data``'s files, the two manifests and ``truth.json`` under ``folder``.

    ``decimals`` ({column: n}): round those columns of the series files to n decimals
    before writing (default: none, every value as ``drilljax.outputs.write_csv`` writes it).
    """
    for name, frame in data["files"].items():
        if decimals:
            frame = frame.round({k: v for k, v in decimals.items() if k in frame.columns})
        dio.write_csv(folder / name, frame)
    dio.write_csv(folder / "drilloff.csv", pd.DataFrame(data["manifest"]))
    dio.write_csv(folder / "drops.csv", pd.DataFrame(data["drops"]))
    dio.write_json(folder / "truth.json", record)


def make_dataset(tool: str, seed: int, folder: Path, size: dict, pool) -> dict:
    """Generate and write one draw's dataset; returns its truth record."""
    t0 = time.perf_counter()
    truth = true_config(tool, seed)
    user = user_config(tool)
    weights = np.linspace(*TOOLS[tool]["weights"], size["n_tests"])
    stream = list(TOOLS).index(tool)
    noise, calibration = SensorNoise(), TorqueCalibration()
    rng = np.random.default_rng([seed, 11, stream])
    data = simulate_lab_data(truth, weights, [_seed_int(seed, 7, i, stream) for i in range(len(weights))], rng,
                             dt_s=size["dt_s"], duration_s=size["duration_s"], tool_label=user.tool, pool=pool,
                             noise=noise, calibration=calibration)
    p = truth.params
    record = {
        "source": "experiments/identification_study.py with experiments.lab_reference (numba explicit Euler)",
        "tool": tool, "seed": seed, "dt_s": size["dt_s"], "start": "lab", "duration_s": size["duration_s"],
        "sample_rate_hz": SAMPLE_RATE_HZ,
        "parameters": {k: float(v) for k, v in p._asdict().items() if k != "perturbation"},
        "user_config": {k: float(getattr(user.params, k)) for k in ("tool_stiffness_n_m", "tool_damping_ns_m",
                                                                     "rack_pinion_ns_m", "seal_ns_m")},
        "tests": data["tests"], "drop_weights_n": data["drop_weights_n"],
        "noise": dataclasses.asdict(noise),
        "torque_calibration": dataclasses.asdict(calibration),
        "generate_seconds": time.perf_counter() - t0,
    }
    write_lab_data(folder, data, record)
    dio.write_text(folder / "rig.toml", user.to_user_toml(["the nominal rig a user starts from"]))
    return record


def _existing(folder: Path, size: dict):
    """The truth record of a dataset already in ``folder`` made at ``size``, else None."""
    try:
        record = json.loads((folder / "truth.json").read_text())
    except (OSError, ValueError):
        return None
    same = (record.get("dt_s") == size["dt_s"] and record.get("duration_s") == size["duration_s"]
            and len(record.get("tests", ())) == size["n_tests"] and (folder / "drops.csv").exists())
    return record if same else None


# ---------------------------------------------------------------- identification

def identify(tool: str, seed: int, folder: Path, truth: dict, options=None, run_options=None,
             method: str | None = None) -> list:
    """Regression and the default fit on one draw; one row per parameter the default fit frees.

    ``options`` None: ``identification.run_fit`` (the CLI's path, with ``run_options``, default FitOptions);
    else ``identification.fitting.fit`` with these options (--quick: one iteration per pass).
    ``method``: the fit's ``numerics.method`` instead of the preset's (``rig.toml`` with
    ``method = ...`` under ``[numerics]``, or ``drilljax fit --set numerics.method=...``).
    """
    from drilljax.config import load_config
    from identification import run_fit
    from identification.data import load_drop_tests
    from identification.fitting import default_free, fit

    cfg = load_config(folder / "rig.toml")
    if method is not None:
        cfg = cfg.replace({"numerics.method": method})
    true = truth["parameters"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dataset = load_drilloff_series(folder / "drilloff.csv")
    load_warnings = [str(w.message) for w in caught]
    drops = load_drop_tests(folder / "drops.csv")
    free = default_free(dataset, drops, cfg)
    try:
        reg = regress(dataset.summary_frame(), cfg.params.radius_m, cfg.params.wearflat_length_m)
        reg_values = {k: (reg.parameters[k].value, reg.parameters[k].stderr) for k in ROCK}
        reg_note = ""
    except ValueError as err:
        reg_values, reg_note = {}, str(err)
    t0 = time.perf_counter()
    result, refusal, fit_warnings = None, "", []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if options is None:  # exactly what ``drilljax fit`` does
                result, _ = run_fit(folder / "rig.toml" if method is None else cfg, folder / "drilloff.csv",
                                    folder / "drops.csv",
                                    folder / "fit", progress=False, options=run_options)
            else:  # --quick: the same fit, fewer iterations
                start = {k: v for k, (v, _) in reg_values.items()}
                result = fit(cfg, dataset, drops, start=start, options=options, progress=False)
                dio.write_json(folder / "fit" / "fit.json", result.to_json_dict())
        fit_warnings = [str(w.message) for w in caught] + list(result.warnings)
    except ValueError as err:  # FitError, DataError: a refusal with its reason
        refusal = f"{type(err).__name__}: {err}"
    except Exception as err:  # noqa: BLE001  (a fault is a result of the study too)
        refusal = f"FAULT {type(err).__name__}: {err}"
        traceback.print_exc()
    seconds = time.perf_counter() - t0
    if refusal:
        dio.write_text(folder / "fit" / "refused.txt", refusal + "\n")
    rows = []
    for name in free:
        value, stderr = ((result.parameters[name]["value"], result.parameters[name]["stderr"])
                         if result is not None else (math.nan, math.nan))
        start = result.parameters[name]["start"] if result is not None else math.nan
        gn = result.parameters[name].get("stderr_gauss_newton", stderr) if result is not None else math.nan
        t = true[name]
        r, r_se = reg_values.get(name, (math.nan, math.nan))
        err = value - t
        rows.append({
            "tool": tool, "seed": seed, "parameter": name, "true": t,
            "configured": float(getattr(cfg.params, name)), "start": start,
            "regression": r, "regression_stderr": r_se, "regression_error_pct": 100 * (r / t - 1),
            "fit": value, "fit_stderr": stderr, "fit_error_pct": 100 * (value / t - 1),
            "fit_error_in_stderr": err / stderr if stderr and np.isfinite(stderr) else math.nan,
            "covered": bool(abs(err) <= 2 * stderr) if np.isfinite(err) and np.isfinite(stderr) else False,
            "fit_stderr_gauss_newton": gn,
            "covered_gauss_newton": bool(abs(err) <= 2 * gn) if np.isfinite(err) and np.isfinite(gn) else False,
            "refused": bool(refusal), "refusal": refusal,
            "converged": bool(result.converged) if result is not None else False,
            "reliable": bool(result.reliable) if result is not None else False,
            "excluded_tests": " ".join(result.excluded) if result is not None else "",
            "rough_tests": " ".join(result.rough_tests) if result is not None else "",
            "fit_seconds": seconds, "generate_seconds": truth["generate_seconds"],
            "fit_simulations": result.simulations if result is not None else 0,
            "regression_note": reg_note,
            "n_warnings": len(fit_warnings) + len(load_warnings),
        })
    notes = {"load_warnings": load_warnings, "fit_warnings": fit_warnings, "refusal": refusal,
             "fit_seconds": seconds}
    dio.write_json(folder / "fit" / "study_notes.json", notes)
    return rows


# ---------------------------------------------------------------- summary

def _fmt(v, f=".2f"):
    return "—" if v is None or not np.isfinite(v) else format(float(v), f)


def summary_markdown(frame: pd.DataFrame, size: dict, wall_s: float, partial: bool = False,
                     method: str | None = None) -> str:
    lines = ["# Identification study on independent lab-like data (issue 11)", "",
             f"Data: experiments.lab_reference (numba explicit Euler), dt = {size['dt_s']:g} s, 'lab' start with a "
             f"random 0.5-3 % kick, {size['n_tests']} drill-off tests of {size['duration_s']:g} s, 4 drops under "
             "W_top = 362.47 N, SPEC §5 files with identification.synthetic's sensor noise. Fit: the default "
             "`drilljax fit` (identification.run_fit), default free parameters, the preset config"
             + (f" with numerics.method = \"{method}\". " if method else ". ")
             + ("QUICK (CI size; the fit stops after one iteration per pass; numbers not meaningful). "
                if size["fit_options"] is not None else "")
             + (f"PARTIAL (the study is still running): {wall_s / 60:.1f} min so far." if partial
                else f"Whole study: {wall_s / 60:.1f} min." if np.isfinite(wall_s)
                else "Merged from runs in parallel (fit times per draw below)."), "",
             "| tool | draws | regression median / max abs error % (rock) | fit median / max abs error % (all free) "
             "| coverage abs(err) <= 2 SE (Gauss-Newton SE alone) | refused | not converged "
             "| fit time median / max [s] |",
             "|---|---|---|---|---|---|---|---|"]
    for tool, g in frame.groupby("tool", sort=False):
        draws = g.seed.nunique()
        reg = g.regression_error_pct.abs().dropna()
        fit_err = g.fit_error_pct.abs().dropna()
        per_draw = g.groupby("seed").first()
        refused = int(per_draw.refused.sum())
        not_conv = int((~per_draw.refused & ~per_draw.converged).sum())
        cov = g.covered.mean()
        lines.append(f"| {tool} | {draws} | {_fmt(reg.median())} / {_fmt(reg.max())} | "
                     f"{_fmt(fit_err.median())} / {_fmt(fit_err.max())} | {cov:.0%} ({int(g.covered.sum())}/{len(g)}; "
                     f"{g.covered_gauss_newton.mean() if 'covered_gauss_newton' in g else math.nan:.0%}) "
                     f"| {refused}/{draws} | {not_conv}/{draws} | {_fmt(per_draw.fit_seconds.median(), '.0f')} / "
                     f"{_fmt(per_draw.fit_seconds.max(), '.0f')} |")
    lines += ["", "Per parameter (errors in %, signed median and max abs over the draws; "
              "err/SE median of abs(error)/SE):", "",
              "| tool | parameter | regression median / max abs | fit median (signed) | fit max abs "
              "| median abs(err)/SE | coverage |",
              "|---|---|---|---|---|---|---|"]
    for (tool, name), g in frame.groupby(["tool", "parameter"], sort=False):
        reg = g.regression_error_pct.dropna()
        fe = g.fit_error_pct.dropna()
        lines.append(f"| {tool} | {name} | {_fmt(reg.abs().median())} / {_fmt(reg.abs().max())} | "
                     f"{_fmt(fe.median())} | {_fmt(fe.abs().max())} | {_fmt(g.fit_error_in_stderr.abs().median())} | "
                     f"{g.covered.mean():.0%} |")
    refusals = frame[frame.refused].groupby(["tool", "seed"]).refusal.first()
    if len(refusals):
        lines += ["", "Refusals:", ""]
        lines += [f"- {tool}, seed {seed}: {reason}" for (tool, seed), reason in refusals.items()]
    flags = frame[~frame.refused].groupby(["tool", "seed"]).agg(
        converged=("converged", "first"), reliable=("reliable", "first"), excluded=("excluded_tests", "first"),
        rough=("rough_tests", "first"), seconds=("fit_seconds", "first"))
    if len(flags):
        lines += ["", "Fits that ran:", ""]
        for (tool, seed), f in flags.iterrows():
            lines.append(f"- {tool}, seed {seed}: converged {f.converged}, reliable {f.reliable}, excluded tests "
                         f"[{f.excluded}], rough tests [{f.rough}], {f.seconds:.0f} s")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes for CI (numbers not meaningful)")
    ap.add_argument("--out", default="results", help="output folder (default: results/)")
    ap.add_argument("--tools", default=None, help=f"comma-separated subset of {', '.join(TOOLS)} "
                    "(default: all; --quick: double-strong)")
    ap.add_argument("--seeds", default=None, help="comma-separated draw seeds (default 1,2,3,4,5; --quick: 1)")
    ap.add_argument("--jobs", type=int, default=2, help="threads generating the data (default 2)")
    ap.add_argument("--data", default=None,
                    help="folder of the draws' datasets (default: OUT/identification_study_data)")
    ap.add_argument("--broyden", action="store_true",
                    help="fit with FitOptions(broyden=True) (Broyden updates of the secant rows; off by default)")
    ap.add_argument("--reuse-data", action="store_true",
                    help="fit a draw's dataset already in --data (same dt, duration, tests) instead of making it again")
    ap.add_argument("--method", default=None, choices=("euler", "imex-euler", "imex-switch"),
                    help="the fit's numerics.method instead of the preset's (default: the preset's)")
    ap.add_argument("--combine", default=None, metavar="CSV,CSV",
                    help="only merge the rows of earlier runs' identification_study.csv files (e.g. one run per tool "
                         "in parallel) into OUT's CSV and summary")
    args = ap.parse_args(argv)
    size = dict(QUICK if args.quick else FULL)
    if size["fit_options"] == "quick":
        # one valley point: the stage runs, at CI cost (the full grid's 58 runs per test took 33 s there)
        size["fit_options"] = FitOptions(max_iterations=1, start="steady", settle_s=0.0,
                                         valley_stiffness_factors=(1.0, 1.1), valley_damping_factors=(1.0,))
    tools = args.tools.split(",") if args.tools else (["double-strong"] if args.quick else list(TOOLS))
    unknown = [t for t in tools if t not in TOOLS]
    if unknown:
        ap.error(f"unknown tools {unknown}; choose among {', '.join(TOOLS)}")
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else list(size["seeds"])
    out = Path(args.out)
    if args.combine:
        frame = pd.concat([pd.read_csv(f, keep_default_na=False, na_values=[""]) for f in args.combine.split(",")],
                          ignore_index=True)
        frame["refusal"] = frame["refusal"].fillna("")
        for col in ("excluded_tests", "rough_tests"):
            frame[col] = frame[col].fillna("").astype(str)
        order = {t: i for i, t in enumerate(TOOLS)}
        frame = frame.sort_values(["tool", "seed"], key=lambda c: c.map(order) if c.name == "tool" else c,
                                  kind="stable")
        dio.write_csv(out / "identification_study.csv", frame)
        text = summary_markdown(frame, size, math.nan, method=args.method)
        dio.write_text(out / "identification_study.md", text)
        print(text)
        return 0
    data_root = Path(args.data) if args.data else out / "identification_study_data"
    t_all = time.perf_counter()

    # compile the reference once
    reference_run(_reference_params(user_config(tools[0]), 1500.0), dt_s=1e-6, duration_s=2e-3,
                  window_start_s=1e-3, start="lab", seed=0, sample_every_s=1e-3)
    folders, truths = {}, {}
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for seed in seeds:  # draw-major: a run stopped early has whole draws of every tool
            for tool in tools:
                folder = data_root / tool.replace("/", "_") / f"seed_{seed}"
                truths[(tool, seed)] = (_existing(folder, size) if args.reuse_data else None) \
                    or make_dataset(tool, seed, folder, size, pool)
                folders[(tool, seed)] = folder
                print(f"== data {tool}, seed {seed}: {truths[(tool, seed)]['generate_seconds']:.1f} s "
                      f"-> {folder}", flush=True)
    generate_s = time.perf_counter() - t_all
    print(f"all data in {generate_s:.0f} s", flush=True)

    rows = []
    for (tool, seed), folder in folders.items():
        new = identify(tool, seed, folder, truths[(tool, seed)], options=size["fit_options"],
                       run_options=FitOptions(broyden=True) if args.broyden else None, method=args.method)
        rows += new
        r0 = new[0] if new else {}
        print(f"== fit {tool}, seed {seed}: {r0.get('fit_seconds', 0):.0f} s, "
              + (f"REFUSED: {r0['refusal']}" if r0.get("refused") else
                 f"converged {r0.get('converged')}, reliable {r0.get('reliable')}: "
                 + ", ".join(f"{r['parameter']} {r['fit_error_pct']:+.2f} % ({r['fit_error_in_stderr']:+.1f} SE)"
                             for r in new)), flush=True)
        # partial results after every fit (a long run can be read while it goes on)
        dio.write_csv(out / "identification_study.csv", pd.DataFrame(rows))
        dio.write_text(out / "identification_study.md",
                       summary_markdown(pd.DataFrame(rows), size, time.perf_counter() - t_all, partial=True,
                                        method=args.method))
    frame = pd.DataFrame(rows)
    wall = time.perf_counter() - t_all
    dio.write_csv(out / "identification_study.csv", frame)
    if len(seeds) > 1:
        dio.write_csv(out / "identification_study_seeds.csv", frame)
    text = summary_markdown(frame, size, wall, method=args.method)
    dio.write_text(out / "identification_study.md", text)
    print(text)
    print(f"wrote {out / 'identification_study.csv'}, {out / 'identification_study.md'}; {wall:.0f} s "
          f"({generate_s:.0f} s generating)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
