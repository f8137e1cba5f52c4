"""identification: bit-rock and rig parameters from lab records (thesis Chapter 5), built on drilljax.

The public API (imported on first use, so that ``drilljax --help`` does not load the fit):

- loading: :func:`load_drilloff_series`, :func:`load_drilloff_summary`, :func:`load_drop_tests`,
  :class:`TorqueCalibration`, :class:`DataError` (``identification.data``; formats in
  docs/data_files.md);
- the closed-form regression (eq. 5.1-5.4): :func:`regress`, :class:`RegressionResult`,
  :class:`RegressionError`;
- the fit of the lab-rig model: :func:`fit`, :class:`FitOptions`, :class:`FitResult`,
  :class:`FitError`, :func:`default_free`, :func:`jackknife_covariance`, and :class:`FitProblem`, the
  fit's model of a dataset (its features, residuals and sensitivities at any parameters);
- the fit from drill-off averages (``drilljax fit --summary``): :func:`fit_summary`, :class:`SummaryOptions`,
  :func:`simulated_means` (a summary's tests simulated as that fit simulates them);
- what the commands do, as functions: :func:`run_regression` (``drilljax regress``), :func:`run_fit`
  (``drilljax fit``), :func:`run_summary_fit` (``drilljax fit --summary``), :func:`run_cuttings`
  (``drilljax cuttings``), each loading, computing and writing its output set; :func:`plot_fit`
  (``fit.png``); :func:`load_summary_or_manifest` (a drill-off summary CSV, or a time-series
  manifest reduced to one);
- :class:`Estimate`: what ``result.parameters[name]`` holds for both (``.value``, ``.stderr``);
  each result's ``to_frame()`` is the parameter table.
"""

import importlib

_EXPORTS = {
    "load_drilloff_series": "identification.data",
    "load_drilloff_summary": "identification.data",
    "load_drop_tests": "identification.data",
    "TorqueCalibration": "identification.data",
    "DataError": "identification.data",
    "regress": "identification.regression",
    "RegressionResult": "identification.regression",
    "RegressionError": "identification.regression",
    "fit": "identification.fitting",
    "FitOptions": "identification.fitting",
    "FitResult": "identification.fitting",
    "FitError": "identification.fitting",
    "FitProblem": "identification.fitting",
    "default_free": "identification.fitting",
    "jackknife_covariance": "identification.fitting",
    "fit_summary": "identification._summary_fit",
    "SummaryOptions": "identification._summary_fit",
    "simulated_means": "identification._summary_fit",
    "run_summary_fit": "identification._commands",
    "Estimate": "identification._estimates",
    "load_summary_or_manifest": "identification._commands",
    "run_regression": "identification._commands",
    "run_fit": "identification._commands",
    "plot_fit": "identification._commands",
    "run_cuttings": "identification._cuttings_command",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'identification' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
