"""Tests of drilljax.config: schema, resolution, refusals, derived params/settings, TOML round trip."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hyp_settings
from hypothesis import strategies as st

from drilljax import PRESETS, TOOL_CONSTANTS, FieldStringParams, LabRigParams, Settings
from drilljax.config import (
    FLOAT32_REASON,
    SCHEMA,
    SECTIONS,
    Config,
    ConfigError,
    config_reference_markdown,
    history_limits,
    key_spec,
    load_config,
    param_key,
    parse_overrides,
    schema_for,
)


def write(tmp_path, text, name="run.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def refused(source, overrides=None, *fragments):
    """Load, expect ConfigError, check every fragment is in the message; return it."""
    with pytest.raises(ConfigError) as info:
        load_config(source, overrides)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


# --------------------------------------------------------------------------- schema


def test_schema_covers_spec_keys():
    expected = {
        "bit": {"radius_m", "blades", "wearflat_length_m"},
        "rock": {"epsilon_pa", "zeta", "sigma_pa", "gamma_mu"},
        "operation": {"omega_rad_s", "wob_n", "applied_weight_n", "bhp_psi", "flow_gpm"},
        "string": {"mass_kg", "inertia_kgm2", "torsional_stiffness_nm_rad"},
        "rig": {"mass_top_kg", "mass_bottom_kg", "weight_bottom_n", "inertia_kgm2", "weight_top_n", "tool",
                "tool_stiffness_n_m", "tool_damping_ns_m", "rack_pinion_ns_m", "seal_ns_m",
                "parasitic_stiffness_nm_rad", "parasitic_damping_nms_rad"},
        "contact": {"c1", "c2", "c3", "c4", "depth_of_cut"},
        "calibration": {"intercept_nm", "per_rpm_nm", "per_amp_nm"},  # Appendix B eq. B.4 (SPEC §4)
        "hydraulics": {"pump_off_force_n", "pump_off_rate_per_gpm", "bhp_quadratic_n_per_psi2",
                       "bhp_linear_n_per_psi", "bhp_constant_n"},  # F_hyd of SPEC §3
        "numerics": {"dt_s", "duration_s", "history_cells", "perturbation", "start",
                     "save_every", "dtype", "method"},
        "analysis": {"window_start_s"},
    }
    got = {}
    for spec in SCHEMA:
        if spec.section:
            got.setdefault(spec.section, set()).add(spec.key)
            assert spec.type in ("float", "int", "str", "bool")
            assert spec.unit and spec.description
    assert got == expected
    assert set(SECTIONS) == set(expected)
    assert {s.key for s in SCHEMA if not s.section} == {"variant", "preset"}


def test_presets_hold_exactly_their_variant_keys():
    # Every schema key of the variant except the derived window start; nothing else.
    for name, tree in PRESETS.items():
        variant = tree["variant"]
        keys = {f"{sec}.{k}" for sec, vals in tree.items() if isinstance(vals, dict) for k in vals}
        want = {s.full for s in schema_for(variant)} - {"analysis.window_start_s"}
        assert keys == want, name


def test_param_key_maps_every_field():
    for variant, cls in ((1, FieldStringParams), (2, LabRigParams)):
        for name in cls._fields:
            full = param_key(name, variant)
            assert full.endswith("." + name)
            assert key_spec(full).applies_to(variant)
    assert param_key("perturbation", 1) == "numerics.perturbation"
    assert param_key("inertia_kgm2", 1) == "string.inertia_kgm2"
    assert param_key("inertia_kgm2", 2) == "rig.inertia_kgm2"
    assert load_config({"variant": 2}).param_key("seal_ns_m") == "rig.seal_ns_m"
    with pytest.raises(KeyError, match="wob_n"):
        param_key("wob_n", 2)


# --------------------------------------------------------------------------- presets and defaults


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_preset_loads_with_its_values(name, tmp_path):
    tree = PRESETS[name]
    cfg = load_config({"preset": name})
    assert cfg.variant == tree["variant"]
    for section, values in tree.items():
        if isinstance(values, dict):
            for key, value in values.items():
                assert cfg.get(f"{section}.{key}") == value, (section, key)
    assert cfg.window_start_s == tree["numerics"]["duration_s"] / 2
    s = cfg.settings
    assert s.n_steps == round(tree["numerics"]["duration_s"] / tree["numerics"]["dt_s"])
    assert s.window_start_step == s.n_steps // 2
    assert s.blades == tree["bit"]["blades"]
    assert s.rigid_coupling == (name == "lab-none")
    assert type(cfg.params) is (FieldStringParams if cfg.variant == 1 else LabRigParams)
    # And through a file written by to_toml.
    path = write(tmp_path, cfg.to_toml())
    assert load_config(path) == cfg


def test_documented_preset_values():
    sim2 = load_config({"variant": 1})  # default preset of variant 1
    assert sim2 == load_config({"preset": "table4.1-sim2"})
    p = sim2.params
    assert (p.omega_rad_s, p.wob_n, p.radius_m, p.wearflat_length_m) == (21.28, 76900.0, 0.108, 0.03)
    assert (p.epsilon_pa, p.zeta, p.sigma_pa, p.gamma_mu) == (60e6, 1.1, 2.67e6, 0.25)
    assert (p.mass_kg, p.inertia_kgm2, p.torsional_stiffness_nm_rad) == (25000.0, 103.8, 470.0)
    assert (p.c1, p.c2, p.c3, p.c4, p.perturbation) == (-2e5, -1.5, 7e4, 2.0, 0.01)
    assert sim2.duration_s == 20.0 and sim2.window_start_s == 10.0 and sim2.tool is None

    assert load_config({"preset": "table4.2-sim10"}).params.wearflat_length_m == pytest.approx(0.012)
    assert load_config({"preset": "table4.2-sim7"}).duration_s == 60.0

    lab = load_config({"variant": 2})
    assert lab == load_config({"preset": "lab-single-strong"})
    q = lab.params
    assert lab.tool == "single-strong"
    assert (q.tool_stiffness_n_m, q.tool_damping_ns_m) == (277_984.99, 2500.0)
    assert (q.applied_weight_n, q.bhp_psi, q.flow_gpm, q.omega_rad_s) == (1894.302, 120.0, 23.95, 24.874)
    assert (q.wearflat_length_m, q.radius_m) == (0.00488, 0.0156)
    assert (q.parasitic_stiffness_nm_rad, q.parasitic_damping_nms_rad) == (1000.0, 8.4)
    assert (q.rack_pinion_ns_m, q.seal_ns_m) == (170.0, 750.0)
    for tool, (k, r) in TOOL_CONSTANTS.items():
        p = load_config({"preset": f"lab-{tool}"}).params
        assert (p.tool_stiffness_n_m, p.tool_damping_ns_m) == (k, r)
    assert load_config({"preset": "lab-none"}).settings.rigid_coupling


def test_settings_and_params_derived():
    cfg = load_config({"variant": 1, "numerics": {"dt_s": 2e-5, "duration_s": 3.0, "save_every": 10,
                                                  "history_cells": 256, "start": "rest",
                                                  "perturbation": -0.2},
                       "analysis": {"window_start_s": 1.0}, "contact": {"depth_of_cut": "delay"},
                       "bit": {"blades": 4}})
    s = cfg.settings
    assert isinstance(s, Settings)
    assert s == Settings(variant=1, blades=4, rigid_coupling=False, depth_of_cut="delay", dt_s=2e-5,
                         n_steps=150_000, history_cells=256, save_every=10, window_start_step=50_000,
                         start="rest", method="euler")
    assert cfg.params.perturbation == -0.2
    assert all(type(v) is float for v in cfg.params)
    assert hash(s) == hash(cfg.settings)  # usable as a jit static argument


# --------------------------------------------------------------------------- files, overrides, order


def test_resolution_order_preset_file_override(tmp_path):
    path = write(tmp_path, """
preset = "table4.1-sim4"
[operation]
omega_rad_s = 30.0
[numerics]
duration_s = 2.0
""")
    cfg = load_config(path, ["operation.omega_rad_s=40", "numerics.start=rest"])
    assert cfg.variant == 1
    assert cfg.get("operation.wob_n") == 30_000.0  # from the preset
    assert cfg.get("operation.omega_rad_s") == 40.0  # override beats file
    assert type(cfg.get("operation.omega_rad_s")) is float  # int accepted and converted
    assert cfg.duration_s == 2.0 and cfg.window_start_s == 1.0  # file beats preset
    assert cfg.settings.start == "rest"
    assert cfg.source == path


def test_override_parsing():
    parsed = parse_overrides(['numerics.start="rest"', "numerics.start=rest", "numerics.dt_s=1e-6",
                              "bit.blades = 4", 'numerics.method="euler" # comment'])
    assert [v for _, v, _ in parsed] == ["rest", "rest", 1e-6, 4, "euler"]
    assert parsed[3][0] == "bit.blades"
    # A newline cannot smuggle a second key in; it stays one (bad) string.
    assert parse_overrides(["numerics.start=rest\nx = 1"])[0][1] == "rest\nx = 1"
    assert parse_overrides({"numerics.start": "rest"}) == [
        ("numerics.start", "rest", "override numerics.start")]
    assert parse_overrides(None) == []
    assert parse_overrides("bit.blades=3")[0][1] == 3
    refused({"variant": 1}, ["numerics.dt_s"], "KEY=VALUE", "numerics.dt_s")
    refused({"variant": 1}, ["=3"], "KEY=VALUE")


def test_overrides_dict_and_top_level():
    base = {"variant": 1}
    assert load_config(base, {"operation.wob_n": 50_000}).params.wob_n == 50_000.0
    assert load_config(base, {"preset": "table4.1-sim1"}).params.omega_rad_s == 63.83
    assert load_config({"preset": "lab-rigid"}, ["variant=2"]).tool == "rigid"
    refused({"preset": "lab-rigid"}, ["variant=1"], "lab-rigid", "variant-2 preset", "variant = 1")
    assert load_config(base, ["variant=2"]).variant == 2
    assert load_config({"numerics.dt_s": 5e-6, "variant": 1}).dt_s == 5e-6  # dotted dict keys


def test_numpy_and_jax_scalars_accepted():
    import jax.numpy as jnp

    cfg = load_config({"variant": 1}, {"operation.wob_n": np.float64(4e4), "bit.blades": np.int64(4),
                                       "rock.zeta": jnp.asarray(1.3)})
    assert cfg.get("operation.wob_n") == 4e4 and type(cfg.get("operation.wob_n")) is float
    assert cfg.get("bit.blades") == 4 and type(cfg.get("bit.blades")) is int
    assert cfg.get("rock.zeta") == pytest.approx(1.3)
    refused({"variant": 1}, {"bit.blades": np.bool_(True)}, "bit.blades", "integer")


# --------------------------------------------------------------------------- refusals: structure


def test_invalid_toml_names_file_and_line(tmp_path):
    path = write(tmp_path, "variant = 1\n[numerics]\ndt_s = = 3\n", "broken.toml")
    refused(path, None, "broken.toml", "invalid TOML", "line 3")


def test_a_byte_order_mark_is_named(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbfvariant = 1\n")  # Windows "UTF-8 with BOM"
    refused(path, None, "bom.toml", "byte-order mark")


def test_deeply_nested_arrays_are_refused_not_a_recursion_error(tmp_path):
    path = write(tmp_path, "variant = 1\nx = " + "[" * 5000 + "]" * 5000 + "\n", "deep.toml")
    refused(path, None, "deep.toml", "nested too deeply")


def test_missing_file(tmp_path):
    refused(tmp_path / "nope.toml", None, "nope.toml", "not found")


def test_unknown_section_suggests(tmp_path):
    path = write(tmp_path, "variant = 1\n[numeric]\ndt_s = 1e-5\n", "typo.toml")
    refused(path, None, "typo.toml", "'numeric'", "did you mean [numerics]")
    refused({"variant": 1, "dt_s": 1e-5}, None, "did you mean numerics.dt_s")


def test_unknown_key_suggests(tmp_path):
    path = write(tmp_path, "variant = 1\n[bit]\nradius = 0.1\n", "typo.toml")
    refused(path, None, "typo.toml", "bit.radius", "did you mean bit.radius_m", "radius_m, blades")
    refused({"variant": 2}, ["rig.tool_stifness_n_m=3"], "rig.tool_stifness_n_m",
            "did you mean rig.tool_stiffness_n_m", "--set rig.tool_stifness_n_m=3")
    refused({"variant": 1}, ["dt_s=1e-6"], "'dt_s'", "did you mean numerics.dt_s")
    refused({"variant": 1}, ["numeric.dt_s=1e-6"], "did you mean numerics.dt_s")
    refused({"variant": 1, "operation": {"mass_kg": 3.0}}, None, "did you mean string.mass_kg")


def test_other_variant_keys_refused(tmp_path):
    path = write(tmp_path, "variant = 2\n[operation]\nwob_n = 1000.0\n", "v2.toml")
    refused(path, None, "v2.toml", "operation.wob_n", "variant 1 only", "variant 2",
            "operation.applied_weight_n")
    refused({"variant": 1}, ["operation.bhp_psi=100"], "operation.bhp_psi", "variant 2 only",
            "variant 1")
    refused({"variant": 2, "string": {"mass_kg": 3.0}}, None, "[string]", "variant 1 only")
    refused({"variant": 1, "rig": {}}, None, "[rig]", "variant 2 only")  # even empty


def test_section_must_be_table():
    refused({"variant": 1, "bit": 3}, None, "[bit]", "table")


def test_variant_and_preset_refusals(tmp_path):
    path = write(tmp_path, 'preset = "lab-rigidd"\n', "p.toml")
    msg = refused(path, None, "p.toml", "unknown preset", "lab-rigidd", "known presets")
    for name in PRESETS:
        assert name in msg
    refused({"numerics": {"dt_s": 1e-5}}, None, "no variant", "variant = 1")
    refused({"variant": 3}, None, "variant = 3", "one of 1, 2")
    refused({"variant": True}, None, "variant", "integer")
    refused({"variant": 1, "preset": "lab-rigid"}, None, "lab-rigid", "variant-2", "variant = 1")
    assert load_config({"variant": 2, "preset": "lab-rigid"}).tool == "rigid"


# --------------------------------------------------------------------------- refusals: types


@pytest.mark.parametrize("key,value,fragment", [
    ("numerics.dt_s", True, "must be a number"),
    ("numerics.dt_s", "1e-5", "got string"),
    ("rock.zeta", [1.0], "got array"),
    ("bit.blades", 6.5, "must be an integer"),
    ("bit.blades", "6", "must be an integer"),
    ("numerics.history_cells", False, "must be an integer"),
    ("numerics.start", 1, "must be a string"),
    ("contact.depth_of_cut", True, "must be a string"),
])
def test_wrong_types(tmp_path, key, value, fragment):
    section, name = key.split(".")
    refused({"variant": 1, section: {name: value}}, None, key, fragment, "allowed")


def test_wrong_type_in_file_names_file(tmp_path):
    path = write(tmp_path, 'variant = 1\n[numerics]\ndt_s = "1e-5"\n', "t.toml")
    refused(path, None, "t.toml", "numerics.dt_s", "got string", "(0, 0.001]")


def test_integral_float_accepted_for_int():
    assert load_config({"variant": 1, "bit": {"blades": 4.0}}).get("bit.blades") == 4


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_refused(value):
    refused({"variant": 1}, {"contact.c2": value}, "contact.c2", "finite")


def test_non_finite_in_toml(tmp_path):
    path = write(tmp_path, "variant = 1\n[rock]\nepsilon_pa = inf\n", "inf.toml")
    refused(path, None, "inf.toml", "rock.epsilon_pa", "finite", ">= 100000")


# --------------------------------------------------------------------------- refusals: ranges

RANGE_CASES = [
    # (variant, key, bad value, range text that must appear)
    (1, "bit.radius_m", 0.0, "in [0.001, 1]"),
    (1, "bit.radius_m", 1e-300, "in [0.001, 1]"),  # ZeroDivisionError in regress before the bound
    (1, "bit.radius_m", 108.0, "in [0.001, 1]"),
    (1, "bit.blades", 0, "an integer in [1, 64]"),
    (1, "bit.wearflat_length_m", 0.0, "in (0, 1]"),
    (1, "rock.epsilon_pa", 0.0, ">= 100000"),
    (1, "rock.epsilon_pa", 1e-300, ">= 100000"),  # ran to a 1 m/s ROP before the bound
    (1, "rock.zeta", -1.0, ">= 0.001"),
    (1, "rock.sigma_pa", -1.0, ">= 0"),
    (1, "rock.gamma_mu", -0.1, ">= 0"),
    (1, "operation.omega_rad_s", 0.0, ">= 0.01"),
    (1, "operation.omega_rad_s", 1e-300, ">= 0.01"),  # exit 0 with d = -3e295 m before the bound
    (1, "operation.wob_n", -1.0, ">= 0"),
    (2, "operation.applied_weight_n", -5.0, ">= 0"),
    (2, "operation.bhp_psi", -1.0, ">= 0"),
    (2, "operation.flow_gpm", -1.0, ">= 0"),
    (1, "string.mass_kg", 0.0, "> 0"),
    (1, "string.inertia_kgm2", -3.0, "> 0"),
    (1, "string.torsional_stiffness_nm_rad", 0.0, "> 0"),
    (2, "rig.mass_top_kg", 0.0, "> 0"),
    (2, "rig.mass_bottom_kg", -1.0, "> 0"),
    (2, "rig.weight_bottom_n", -1.0, ">= 0"),
    (2, "rig.inertia_kgm2", 0.0, "> 0"),
    (2, "rig.weight_top_n", 0.0, "> 0"),
    (2, "rig.weight_top_n", -362.47, "> 0"),
    (2, "rig.rack_pinion_ns_m", -1.0, ">= 0"),
    (2, "rig.seal_ns_m", -1.0, ">= 0"),
    (2, "rig.parasitic_stiffness_nm_rad", 0.0, "> 0"),
    (2, "rig.parasitic_damping_nms_rad", -1.0, ">= 0"),
    (1, "contact.c1", 0.0, "< 0"),
    (1, "contact.c3", 0.0, "> 0"),
    (1, "numerics.dt_s", 0.0, "in (0, 0.001]"),
    (1, "numerics.dt_s", 2e-3, "in (0, 0.001]"),
    (1, "numerics.duration_s", 0.0, "> 0"),
    (1, "numerics.history_cells", 3, "an integer in [4, 1048576]"),
    (1, "numerics.history_cells", 2**20 + 1, "an integer in [4, 1048576]"),
    (1, "numerics.perturbation", 0.6, "in [-0.5, 0.5]"),
    (1, "numerics.perturbation", -0.51, "in [-0.5, 0.5]"),
    (1, "numerics.save_every", 0, "an integer >= 1"),
    (1, "analysis.window_start_s", -1.0, ">= 0"),
]


@pytest.mark.parametrize("variant,key,value,range_text", RANGE_CASES)
def test_out_of_range(tmp_path, variant, key, value, range_text):
    section, name = key.split(".")
    path = write(tmp_path, f"variant = {variant}\n[{section}]\n{name} = {value!r}\n", "r.toml")
    refused(path, None, "r.toml", key, "out of range", range_text)
    # Same refusal from an override, which is named as such.
    refused({"variant": variant}, [f"{key}={value!r}"], key, range_text, f"--set {key}=")


def test_range_boundaries_accepted():
    ok = load_config({"variant": 1}, {"numerics.perturbation": 0.5, "numerics.dt_s": 1e-3,
                                      "numerics.history_cells": 4, "rock.sigma_pa": 0,
                                      "rock.gamma_mu": 0, "operation.wob_n": 0,
                                      "bit.radius_m": 1.0, "numerics.save_every": 1,
                                      "analysis.window_start_s": 0})
    assert ok.params.perturbation == 0.5 and ok.window_start_s == 0.0


def test_choices_refused():
    refused({"variant": 1}, ["contact.depth_of_cut=deep"], "contact.depth_of_cut", '"surface", "delay"')
    refused({"variant": 1}, ["numerics.start=moving"], "numerics.start", '"steady", "rest"')
    refused({"variant": 2}, ["rig.tool=soft"], "rig.tool", '"rigid", "single-strong"', '"custom"')


def test_float32_refused_with_reason(tmp_path):
    path = write(tmp_path, 'variant = 1\n[numerics]\ndtype = "float32"\n', "f32.toml")
    msg = refused(path, None, "f32.toml", "numerics.dtype", "float32", "1277 rad", "1.2e-4",
                  "2.1e-4", "1.0e-3", "use float64")
    assert FLOAT32_REASON in msg
    # The numbers quoted are those of table4.1-sim2 at 60 s.
    p = load_config({"preset": "table4.1-sim2"}).params
    theta = p.omega_rad_s * 60.0
    assert round(theta) == 1277
    assert float(np.spacing(np.float32(theta))) == pytest.approx(1.2e-4, rel=0.02)
    assert p.omega_rad_s * 1e-5 == pytest.approx(2.1e-4, rel=0.02)
    assert 2 * math.pi / (6 * 1024) == pytest.approx(1.0e-3, rel=0.03)
    assert load_config({"variant": 1}, ["numerics.dtype=float64"]).get("numerics.dtype") == "float64"


def test_unknown_method_is_refused_with_the_implemented_ones():
    refused({"variant": 1}, ["numerics.method=rk4"], "numerics.method", "rk4", '"euler"', '"imex-euler"')


def test_method_defaults_per_variant_and_either_can_be_chosen():
    assert load_config({"preset": "lab-single-strong"}).settings.method == "imex-switch"
    assert load_config({"variant": 1}).settings.method == "euler"
    assert load_config({"preset": "lab-rigid"}, {"numerics.method": "euler"}).settings.method == "euler"


def test_duration_shorter_than_one_sample(tmp_path):
    path = write(tmp_path, "variant = 1\n[numerics]\nduration_s = 0.0005\n", "d.toml")
    refused(path, None, "d.toml", "numerics.duration_s", "dt_s * numerics.save_every", "0.001 s")
    # Exactly one sample is fine.
    assert load_config({"variant": 1}, {"numerics.duration_s": 1e-3}).settings.n_steps == 100


def test_window_start_must_lie_in_duration(tmp_path):
    path = write(tmp_path, "variant = 1\n[analysis]\nwindow_start_s = 20.0\n", "w.toml")
    refused(path, None, "w.toml", "analysis.window_start_s", "[0, numerics.duration_s)", "[0, 20)")
    refused({"variant": 1}, {"analysis.window_start_s": 20.0 - 1e-7}, "analysis.window_start_s")
    assert load_config({"variant": 1}, {"analysis.window_start_s": 19.99}).settings.window_start_step \
        == 1_999_000


def test_applied_weight_not_below_bottom_weight():
    refused({"variant": 2}, {"operation.applied_weight_n": 50.0}, "operation.applied_weight_n",
            "rig.weight_bottom_n = 84.06")
    assert load_config({"variant": 2}, {"operation.applied_weight_n": 84.06}).params.applied_weight_n == 84.06


# --------------------------------------------------------------------------- dt vs history cells


def test_history_boundary():
    omega, blades, cells = 21.28, 6, 1024
    lim = history_limits(omega, 1e-5, blades, cells)
    dt_max = lim["max_dt_s"]
    assert 1.5 * omega * dt_max <= 2 * math.pi / (blades * cells)
    assert dt_max == pytest.approx(2 * math.pi / (blades * cells * 1.5 * omega), rel=1e-12)
    base = {"variant": 1, "operation": {"omega_rad_s": omega}, "bit": {"blades": blades},
            "numerics": {"history_cells": cells}}
    assert load_config(base, {"numerics.dt_s": dt_max}).dt_s == dt_max  # on the boundary: accepted
    msg = refused(base, {"numerics.dt_s": dt_max * (1 + 1e-9)}, "numerics.dt_s",
                  "numerics.history_cells = 1024", "at most one cell crossing",
                  "1.5 * operation.omega_rad_s * numerics.dt_s <= 2*pi/(bit.blades * numerics.history_cells)")
    assert "numerics.dt_s <= 3.2e-05" in msg  # printed rounded down, so it is accepted


def test_history_refusal_suggestions_are_accepted(tmp_path):
    path = write(tmp_path, "variant = 1\n[numerics]\ndt_s = 1e-4\n", "h.toml")
    msg = refused(path, None, "h.toml", "too large for numerics.history_cells",
                  "use numerics.history_cells <= 328 or numerics.dt_s <= ")
    k_max = history_limits(21.28, 1e-4, 6, 1024)["max_history_cells"]
    assert k_max == 328
    load_config(path, {"numerics.history_cells": k_max})
    refused(path, {"numerics.history_cells": k_max + 1}, "numerics.history_cells = 329")
    dt_text = msg.rsplit("numerics.dt_s <= ", 1)[1]
    assert load_config(path, {"numerics.dt_s": float(dt_text)}).dt_s == float(dt_text)


def test_history_refusal_when_no_cell_count_fits():
    # Omega*dt so large that even the minimum K = 4 fails: only dt is suggested.
    msg = refused({"variant": 1}, {"operation.omega_rad_s": 400.0, "numerics.dt_s": 1e-3},
                  "numerics.dt_s", "use numerics.dt_s <= ")
    assert "history_cells <=" not in msg


# --------------------------------------------------------------------------- tools


def test_tool_constants_from_table_and_conflicts(tmp_path):
    for tool, (k, r) in TOOL_CONSTANTS.items():
        cfg = load_config({"variant": 2}, {"rig.tool": tool})
        assert (cfg.params.tool_stiffness_n_m, cfg.params.tool_damping_ns_m) == (k, r)
    # A named preset's constants are replaced by the new tool's table values.
    cfg = load_config({"preset": "lab-rigid", "rig": {"tool": "double-strong"}})
    assert cfg.params.tool_stiffness_n_m == 662_428.95
    # An explicit value equal to the table is fine; a different one is refused.
    load_config({"variant": 2, "rig": {"tool": "rigid", "tool_stiffness_n_m": 3e7,
                                       "tool_damping_ns_m": 2500}})
    path = write(tmp_path, 'variant = 2\n[rig]\ntool = "rigid"\ntool_damping_ns_m = 100.0\n', "tool.toml")
    refused(path, None, "tool.toml", "rig.tool_damping_ns_m = 100", 'rig.tool = "rigid"', "2500",
            'tool = "custom"')
    refused({"variant": 2}, ["rig.tool_stiffness_n_m=1e6"], "rig.tool_stiffness_n_m",
            '"single-strong"', '"custom"', "--set rig.tool_stiffness_n_m=1e6")


def test_custom_tool():
    cfg = load_config({"variant": 2, "rig": {"tool": "custom", "tool_stiffness_n_m": 1e6,
                                             "tool_damping_ns_m": 100}})
    assert (cfg.params.tool_stiffness_n_m, cfg.params.tool_damping_ns_m) == (1e6, 100.0)
    assert cfg.tool == "custom" and not cfg.settings.rigid_coupling
    refused({"variant": 2, "rig": {"tool": "custom", "tool_stiffness_n_m": 1e6}}, None,
            'rig.tool = "custom"', "missing: rig.tool_damping_ns_m")
    refused({"variant": 2}, ["rig.tool=custom"], "rig.tool_stiffness_n_m, rig.tool_damping_ns_m")
    # A named preset provides them.
    cfg = load_config({"preset": "lab-double-strong"}, ["rig.tool=custom", "rig.tool_stiffness_n_m=5e5"])
    assert (cfg.params.tool_stiffness_n_m, cfg.params.tool_damping_ns_m) == (5e5, 2500.0)
    refused({"variant": 2}, {"rig.tool": "custom", "rig.tool_stiffness_n_m": 0.0,
                             "rig.tool_damping_ns_m": 1.0}, "rig.tool_stiffness_n_m", "> 0")


def test_tool_none_rigid_coupling():
    cfg = load_config({"variant": 2}, ["rig.tool=none"])
    assert cfg.settings.rigid_coupling and cfg.tool == "none"
    assert load_config({"variant": 2, "rig": {"tool": "none", "tool_stiffness_n_m": 1.0}}).tool == "none"


# --------------------------------------------------------------------------- Config API


def test_round_trip_customised(tmp_path):
    cfg = load_config({"variant": 2}, {"rig.tool": "custom", "rig.tool_stiffness_n_m": 123456.789,
                                       "rig.tool_damping_ns_m": 0.1 + 0.2, "numerics.duration_s": 0.3,
                                       "analysis.window_start_s": 0.1, "numerics.start": "rest",
                                       "contact.c2": -1e-300, "rock.epsilon_pa": 1.2345678901234567e8})
    text = cfg.to_toml()
    tree = tomllib.loads(text)
    assert "preset" not in tree and tree["rig"]["tool"] == "custom"
    back = load_config(write(tmp_path, text))
    assert back == cfg and back.tree == cfg.tree and back.params == cfg.params
    assert back.settings == cfg.settings
    assert hash(back) == hash(cfg)
    assert load_config(cfg.tree) == cfg  # the tree alone is a valid config dict
    assert load_config(cfg, ["numerics.duration_s=1"]).duration_s == 1.0


@hyp_settings(max_examples=40, deadline=None)
@given(
    wob=st.floats(0, 1e6, allow_nan=False),
    zeta=st.floats(1e-3, 10, allow_nan=False),
    c2=st.floats(-1e3, 1e3, allow_nan=False),
    pert=st.floats(-0.5, 0.5, allow_nan=False),
    cells=st.integers(4, 3280),  # 3280: the largest K at dt = 1e-5, Omega = 21.28
)
def test_round_trip_property(wob, zeta, c2, pert, cells):
    cfg = load_config({"variant": 1}, {"operation.wob_n": wob, "rock.zeta": zeta, "contact.c2": c2,
                                       "numerics.perturbation": pert, "numerics.history_cells": cells})
    assert load_config(tomllib.loads(cfg.to_toml())) == cfg


def test_write_toml(tmp_path):
    cfg = load_config({"variant": 1})
    path = cfg.write_toml(tmp_path / "sub" / "fitted.toml")
    assert load_config(path) == cfg
    assert [p.name for p in path.parent.iterdir()] == ["fitted.toml"]  # no temporary left behind
    # Readable like a file open() writes, not private like the temporary (it once stayed 0600).
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert path.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777


def test_get_and_properties():
    cfg = load_config({"variant": 2})
    assert cfg.get("variant") == 2
    assert cfg.get("rig.tool") == "single-strong"
    with pytest.raises(KeyError, match="operation.applied_weight_n"):
        cfg.get("operation.wob_n")
    assert cfg.dt_s == 1e-5 and cfg.duration_s == 4.0 and cfg.window_start_s == 2.0


def test_replace_revalidates_and_follows_derived_defaults(tmp_path):
    path = write(tmp_path, "variant = 1\n[numerics]\nduration_s = 8.0\n", "base.toml")
    cfg = load_config(path)
    longer = cfg.replace({"numerics.duration_s": 30.0})
    assert longer.window_start_s == 15.0  # derived default follows the new duration
    assert cfg.duration_s == 8.0 and cfg.window_start_s == 4.0  # original untouched
    assert cfg.replace(["operation.wob_n=1e4"]).params.wob_n == 1e4
    refused_msg = pytest.raises(ConfigError, cfg.replace, {"operation.wob_n": -1.0})
    assert "base.toml" in str(refused_msg.value) and "replace(operation.wob_n)" in str(refused_msg.value)
    fixed = load_config(path, {"analysis.window_start_s": 1.0})
    assert fixed.replace({"numerics.duration_s": 30.0}).window_start_s == 1.0  # explicit stays
    # A tool change re-derives the constants.
    lab = load_config({"variant": 2})
    assert lab.replace({"rig.tool": "rigid"}).params.tool_stiffness_n_m == 3e7
    # A hand-built Config (no layers) can still be replaced.
    bare = Config(variant=1, tree=cfg.tree)
    assert bare.replace({"bit.blades": 3}).get("bit.blades") == 3


def test_with_params():
    cfg = load_config({"variant": 1})
    p = cfg.params._replace(epsilon_pa=80e6, perturbation=0.0)
    new = cfg.with_params(p)
    assert new.params == p and new.get("rock.epsilon_pa") == 80e6
    assert new.get("numerics.perturbation") == 0.0
    assert cfg.with_params(cfg.params) == cfg
    assert cfg.with_params({"zeta": np.float64(1.4)}).params.zeta == 1.4
    with pytest.raises(TypeError):
        cfg.with_params(load_config({"variant": 2}).params)
    with pytest.raises(ConfigError, match="rock.zeta"):
        cfg.with_params(p._replace(zeta=-1.0))

    lab = load_config({"variant": 2})
    assert lab.with_params(lab.params) == lab  # unchanged tool constants keep the named tool
    fitted = lab.with_params(lab.params._replace(tool_stiffness_n_m=300_000.0, seal_ns_m=700.0))
    assert fitted.tool == "custom"
    assert fitted.params.tool_stiffness_n_m == 300_000.0 and fitted.params.tool_damping_ns_m == 2500.0
    assert load_config(tomllib.loads(fitted.to_toml())) == fitted


def test_config_is_hashable_and_equality_ignores_source(tmp_path):
    a = load_config({"variant": 1})
    b = load_config(write(tmp_path, a.to_toml()))
    assert a == b and hash(a) == hash(b) and a.source is None and b.source is not None
    assert a != a.replace({"bit.blades": 5})


# --------------------------------------------------------------------------- docs


def test_reference_markdown_lists_every_key():
    md = config_reference_markdown()
    for spec in SCHEMA:
        assert f"`{spec.key}`" in md
        assert spec.range_text.replace("|", "\\|") in md or spec.key == "preset"
    for name in PRESETS:
        assert f"`{name}`" in md
    for fragment in ("custom", "rigid_coupling", "float32", "1277", "duration_s / 2", "277984.99",
                     "[numerics]", "1.5 * operation.omega_rad_s"):
        assert fragment in md


def test_reference_example_loads():
    md = config_reference_markdown()
    example = md.split("```toml\n", 1)[1].split("```", 1)[0]
    cfg = load_config(tomllib.loads(example))
    assert cfg.tool == "custom" and cfg.params.tool_stiffness_n_m == 4.0e5


def test_user_toml_writes_only_what_was_set_and_derived_keys_follow(tmp_path):
    cfg = load_config({"preset": "lab-single-strong", "operation": {"applied_weight_n": 1900.0}},
                      overrides={"numerics.duration_s": 3.0})
    cfg = cfg.with_params({"epsilon_pa": 5.5e7})
    text = cfg.to_user_toml(["made by a test"])
    tree = tomllib.loads(text)
    assert text.startswith("# made by a test\n")
    assert tree == {"variant": 2, "preset": "lab-single-strong", "operation": {"applied_weight_n": 1900.0},
                    "numerics": {"duration_s": 3.0}, "rock": {"epsilon_pa": 5.5e7}}
    back = load_config(write(tmp_path, text))
    assert back == cfg
    # the analysis window was derived (half the duration) and stays derived
    assert back.replace({"numerics.duration_s": 2.0}).window_start_s == 1.0
    # a complete to_toml pins it instead
    assert load_config(tomllib.loads(cfg.to_toml())).replace({"numerics.duration_s": 2.0}).window_start_s == 1.5


def test_a_run_too_large_for_the_memory_is_refused_before_compute():
    with pytest.raises(ConfigError, match=r"use numerics.save_every >= \d+"):
        load_config({"preset": "table4.1-sim2"}, overrides={"numerics.duration_s": 1e6, "numerics.save_every": 1})


@pytest.mark.parametrize("key, value", [("operation.flow_gpm", 5000.0), ("operation.bhp_psi", 1e6),
                                        ("hydraulics.pump_off_rate_per_gpm", 1e308),
                                        ("hydraulics.bhp_constant_n", -1e308)])
def test_hydraulic_fits_far_outside_the_rig_are_refused(key, value):
    # flow 5000 gpm overflowed exp(0.339 Q) and failed after 24 s; bhp 1e6 psi drilled at -3.4e6 m/s; a
    # [hydraulics] coefficient at 1e308 was blamed on operation.flow_gpm: the refusal names the key set
    with pytest.raises(ConfigError, match="hydraulic force") as info:
        load_config({"preset": "lab-single-strong"}, overrides={key: value})
    assert f"(from override {key})" in str(info.value), str(info.value)
