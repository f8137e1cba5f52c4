"""Where the default fit lands from three starts, on one draw of the identification study (issue 11).

The draw's data are made by ``experiments/identification_study.py`` (the independent reference,
a random lab start, 6 tests of 12 s, 4 drops). This fits them three ways, every default free
parameter free and the default options:

* ``regression``: what ``drilljax fit`` does (start from the regression, or the config's values
  if those fit better);
* ``truth``: started at the true values (is the truth a minimum of the loss?);
* ``rock-first``: the rock parameters, R_rp and R_seal first with the tool at the config's
  constants, then everything from there.

    python experiments/identification_starts.py DRAW_FOLDER [--out results] [--starts regression,truth,rock-first]
        [--method M]

``--method M`` fits under ``numerics.method = M`` instead of the draw's ``rig.toml``'s.

Writes ``identification_starts.csv``: start, method, parameter, truth, fit, error %, error / SE, final
loss, fit seconds. About 10 minutes per start on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pandas as pd

import drilljax  # noqa: F401  (float64 and the XLA flags before any JAX code)
from drilljax import outputs as dio
from drilljax.config import load_config
from identification.data import load_drilloff_series, load_drop_tests
from identification.fitting import ROCK_PARAMETERS, default_free, fit
from identification.regression import regress

STARTS = ("regression", "truth", "rock-first")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("draw", help="a draw's folder (drilloff.csv, drops.csv, rig.toml, truth.json)")
    ap.add_argument("--out", default="results", help="output folder (default: results/)")
    ap.add_argument("--starts", default=",".join(STARTS), help=f"comma-separated subset of {', '.join(STARTS)}")
    ap.add_argument("--method", default=None, help="the fit's numerics.method instead of rig.toml's")
    args = ap.parse_args(argv)
    starts = args.starts.split(",")
    if unknown := [s for s in starts if s not in STARTS]:
        ap.error(f"unknown starts {unknown}; choose among {', '.join(STARTS)}")
    folder = Path(args.draw)
    truth = json.loads((folder / "truth.json").read_text())["parameters"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dataset = load_drilloff_series(folder / "drilloff.csv")
    drops = load_drop_tests(folder / "drops.csv")
    cfg = load_config(folder / "rig.toml")
    if args.method is not None:  # checked by the config before any compute
        cfg = cfg.replace({"numerics.method": args.method})
    free = default_free(dataset, drops, cfg)
    reg = regress(dataset.summary_frame(), cfg.params.radius_m, cfg.params.wearflat_length_m)
    from_regression = {k: reg.parameters[k].value for k in ROCK_PARAMETERS}
    rows = []
    for name in starts:
        t0 = time.perf_counter()
        if name == "regression":
            result = fit(cfg, dataset, drops, free=free, start=from_regression, progress=False)
        elif name == "truth":
            result = fit(cfg, dataset, drops, free=free, start={k: truth[k] for k in free}, progress=False)
        else:
            first = fit(cfg, dataset, drops, free=tuple(ROCK_PARAMETERS) + ("rack_pinion_ns_m", "seal_ns_m"),
                        start=from_regression, progress=False)
            result = fit(cfg, dataset, drops, free=free, start={k: v["value"] for k, v in first.parameters.items()},
                         progress=False)
        seconds = time.perf_counter() - t0
        for p, est in result.parameters.items():
            rows.append({"start": name, "method": cfg.settings.method, "parameter": p, "true": truth[p],
                         "fit": est["value"],
                         "fit_stderr": est["stderr"], "fit_error_pct": 100 * (est["value"] / truth[p] - 1),
                         "fit_error_in_stderr": (est["value"] - truth[p]) / est["stderr"],
                         "final_loss": result.loss_history[-1], "reliable": result.reliable,
                         "fit_seconds": seconds})
        print(f"== {name}: {seconds:.0f} s, loss {result.loss_history[-1]:.2f}: "
              + ", ".join(f"{r['parameter']} {r['fit_error_pct']:+.2f} %" for r in rows if r["start"] == name),
              flush=True)
    dio.write_csv(Path(args.out) / "identification_starts.csv", pd.DataFrame(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
