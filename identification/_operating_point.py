"""A test's operating point as a config, and the fit's error type.

Each drill-off test is simulated at its own applied weight, speed, pressure, flow and tool (its
manifest row, SPEC §5); a drop test under the rig's own weights (SPEC §5: W_top the drop's
manifest ``weight_n`` if given, else ``rig.weight_top_n``; never ``operation.applied_weight_n``).
"""

from __future__ import annotations

from drilljax import ConfigError

__all__ = ["FitError", "test_config", "operation", "median_test", "fitted_config", "drop_weight_n",
           "MANIFEST_COLUMN"]


class FitError(ValueError):
    """The data cannot identify what was asked (e.g. a free parameter nothing depends on)."""


def drop_weight_n(drop, params) -> float:
    """W_top of a drop test [N]: its manifest ``weight_n`` if given, else the config's ``rig.weight_top_n``."""
    weight = getattr(drop, "weight_n", None)
    return float(params.weight_top_n if weight is None else weight)


MANIFEST_COLUMN = {"operation.applied_weight_n": "applied_weight_n", "operation.omega_rad_s": "omega_rad_s",
                    "operation.bhp_psi": "bhp_psi", "operation.flow_gpm": "flow_gpm", "rig.tool": "tool"}


def test_config(config, test, manifest=None):
    """The config at the test's operating point. A manifest value the rig cannot take is reported at
    the manifest's line and column, not as the config's (the config did not set it)."""
    ops = operation(test, config)
    try:
        return config.replace(ops)
    except ConfigError as err:
        text = str(err)
        key = next((k for k in ops if k in text), None)
        if key is None:
            raise
        where = f"{manifest}, line {test.manifest_line}" if manifest else f"manifest line {test.manifest_line}"
        reason = text.split(" is out of range: ", 1)[-1] if " is out of range: " in text else text
        value = f"{ops[key]:g}" if isinstance(ops[key], (int, float)) else repr(ops[key])
        raise FitError(f"{where}, column '{MANIFEST_COLUMN.get(key, key)}': test {test.test_id}'s "
                       f"{key.split('.')[-1]} = {value} cannot be simulated with this rig: {reason}") from None


def operation(test, config) -> dict:
    """The test's operating point as config overrides. A config with its own tool constants
    ("custom", e.g. a previous fitted.toml) keeps them: the manifest's tool label (Table 5.2)
    would conflict with them."""
    ops = test.operation()
    if config.tool == "custom":
        ops.pop("rig.tool", None)
    return ops


def median_test(tests):
    """The drill-off test of median applied weight (the lower middle one of an even count), or None."""
    tests = sorted(tests, key=lambda t: t.applied_weight_n)
    return tests[(len(tests) - 1) // 2] if tests else None


def fitted_config(config, fitted: dict, tests):
    """The config with the fitted values, at the median test's operating point (a meaningful one:
    a rig config's applied weight may be anything, e.g. the weight with no plates)."""
    out = config.with_params({name: float(value) for name, value in fitted.items()})
    test = median_test(tests)
    if test is not None:
        ops = {k: v for k, v in operation(test, config).items() if k.startswith("operation.")}
        out = out.replace(ops)
    return out
