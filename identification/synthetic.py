"""Synthetic lab data: the variant-2 rig simulated with known parameters, seen through sensors.

``make_lab_dataset`` simulates drill-off tests over a range of applied weights and
drop tests, samples them at 1000 Hz like the thesis's DAQ (§5.1.1) and adds:

* WOB and motor current as means over each 1 ms sample interval (a DAQ's
  anti-alias averaging; bit-bounce impacts are shorter than a sample);
* load-cell noise on WOB [N];
* motor-current noise: the torque is recorded as motor current through the
  Appendix B calibration (eq. B.4) inverted, i = (T - 59.985 + 0.295 rpm)/26.48;
* position-transducer noise on the head position and laser noise on the tool
  deflection; the bit position is head position - deflection, as the rig
  derives it, so it carries both noises;
* speed noise on Omega (the grooved-disc estimate);
* the rotor-unbalance axial vibration the thesis measured off bottom at 1x, 2x
  and 3x Omega (Fig. 5.18-5.19), on the positions;
* a constant offset on every position (the files may carry any).

It writes the SPEC §5 files: ``drilloff.csv`` (manifest) with ``drilloff/*.csv``,
``drops.csv`` (with the ``weight_n`` each drop fell under: the rig's own weight,
``rig.weight_top_n``, by default) with ``drops/*.csv``, plus ``truth.json`` (the true
parameters and the noise model) and ``rig.toml`` (the config the data was made with).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from drilljax import outputs, simulate_batch, simulate_drop
from identification.data import TorqueCalibration

SAMPLE_RATE_HZ = 1000.0


@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the sensor noise and the unbalance amplitudes (SI)."""

    load_cell_n: float = 5.0
    motor_current_a: float = 0.01
    head_position_m: float = 2e-6
    tool_deflection_m: float = 0.5e-6
    speed_rad_s: float = 0.05
    drop_position_m: float = 2e-4
    # Rotor unbalance, Fig. 5.18-5.19: peaks at 1x, 2x, 3x Omega, about ten times the
    # simulated bit-rock vibration of Fig. 5.17.
    unbalance_m: tuple = (30e-6, 12e-6, 6e-6)

    @classmethod
    def none(cls) -> "SensorNoise":
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0))


def _batch(params, **fields):
    n = len(next(iter(fields.values())))
    base = jax.tree_util.tree_map(lambda x: jnp.full(n, x, jnp.float64), params)
    return base._replace(**{k: jnp.asarray(v, jnp.float64) for k, v in fields.items()})


def _drop_weights(given, default: float, n: int) -> list:
    """W_top per drop [N]: ``given`` (a number or one per drop), else ``default``; each finite and > 0."""
    if given is None:
        weights = [default] * n
    elif np.ndim(given) == 0:
        weights = [float(given)] * n
    else:
        weights = [float(w) for w in given]
        if len(weights) != n:
            raise ValueError(f"drop_weights_n gives {len(weights)} weights for {n} drops")
    for w in weights:
        if not (np.isfinite(w) and w > 0):
            raise ValueError(f"drop weight {w!r} N must be a finite number > 0")
    return weights


def make_lab_dataset(config, out_dir, *, applied_weights_n, duration_s: float = 4.0, seed: int = 0,
                     noise: SensorNoise = SensorNoise(), drop_kinds=("head", "head", "string", "string"),
                     drop_duration_s: float = 0.5, drop_weights_n=None, perturbation: float | None = None,
                     calibration: TorqueCalibration | None = None, tool_label: str | None = None,
                     progress: bool = True) -> dict:
    """Simulate and write a synthetic lab dataset in the SPEC §5 formats.

    Args:
      config: a variant-2 ``Config`` holding the TRUE parameters. Each drill-off
        test runs at one of ``applied_weights_n`` with the config's speed, pressure
        and flow. The drops fall under the rig's own weight (SPEC §5):
        ``rig.weight_top_n`` (362.47 N in the lab presets), never
        ``operation.applied_weight_n``.
      out_dir: folder to write (created).
      applied_weights_n: the drill-off tests' total applied weights [N].
      duration_s: length of each drill-off record [s]; the run starts in steady
        drilling with a ``perturbation`` kick on V (default: the config's).
      seed: NumPy random seed of the noise.
      drop_weights_n: W_top of each drop [N], one number for all or one per
        ``drop_kinds`` (default: the config's ``rig.weight_top_n``); written to the
        drop manifest's ``weight_n`` column.
      tool_label: the manifest's ``tool`` column (default: the config's tool). A lab
        names its tool configuration ("double-strong") even when the true constants
        differ from Table 5.2, which is what a fit then finds out.

    Returns:
      The truth record written to ``truth.json``.
    """
    if calibration is None:  # the config's [calibration], Appendix B's coefficients by default
        calibration = TorqueCalibration.from_config(config)
    if config.variant != 2:
        raise ValueError("synthetic lab data needs a variant-2 (lab rig) config")
    out = Path(out_dir)
    rng = np.random.default_rng(seed)
    dt = config.dt_s
    save_every = max(1, round(1.0 / (SAMPLE_RATE_HZ * dt)))
    overrides = {"numerics.duration_s": duration_s, "numerics.save_every": save_every}
    if perturbation is not None:
        overrides["numerics.perturbation"] = perturbation
    run = config.replace(overrides)
    weights = [float(w) for w in applied_weights_n]
    for w in weights:  # validate every weight before any compute
        run.replace({"operation.applied_weight_n": w})
    p = run.params
    drop_weights = _drop_weights(drop_weights_n, float(p.weight_top_n), len(drop_kinds))
    batch = _batch(p, applied_weight_n=weights)
    # The DAQ averages the load cell and the motor current over each sample interval.
    trajectories = simulate_batch(batch, dataclasses.replace(run.settings, interval_mean_forces=True))

    manifest, files = [], {}
    omega0 = float(p.omega_rad_s)
    for i, w in enumerate(weights):
        tr = jax.tree_util.tree_map(lambda x: np.asarray(x[i]) if x is not None else None, trajectories)
        t = tr.t
        n = t.size
        unbalance = sum(a * np.sin((k + 1) * omega0 * t + rng.uniform(0, 2 * np.pi))
                        for k, a in enumerate(noise.unbalance_m))
        head = tr.head_position + 0.05 + unbalance + rng.normal(0, noise.head_position_m, n)
        deflection = tr.tool_compression + rng.normal(0, noise.tool_deflection_m, n)
        omega_meas = tr.omega + rng.normal(0, noise.speed_rad_s, n)
        current = calibration.current_rms(tr.tob, tr.omega) + rng.normal(0, noise.motor_current_a, n)
        frame = pd.DataFrame({
            "time_s": t,
            "wob_n": tr.wob + rng.normal(0, noise.load_cell_n, n),
            "omega_rad_s": omega_meas,
            "bit_position_m": head - deflection,
            "motor_current_a": current,
            "head_position_m": head,
            "tool_deflection_m": deflection,
        })
        name = f"drilloff/test_{i + 1:02d}.csv"
        files[name] = frame
        manifest.append({"test_id": f"T{i + 1:02d}", "file": name, "applied_weight_n": w,
                         "omega_rad_s": omega0, "bhp_psi": float(p.bhp_psi), "flow_gpm": float(p.flow_gpm),
                         "tool": tool_label or run.tool})

    drops = []
    n_drop = round(drop_duration_s / dt)
    for j, kind in enumerate(drop_kinds):
        q = p._replace(weight_top_n=drop_weights[j])
        t, pos = (np.asarray(x) for x in simulate_drop(q, kind=kind, dt_s=dt, n_steps=n_drop,
                                                         save_every=save_every,
                                                         rigid_coupling=run.settings.rigid_coupling))
        pos = pos + rng.normal(0, noise.drop_position_m, t.size)
        pos[0] = 0.0  # "0 at release"
        name = f"drops/drop_{j + 1:02d}.csv"
        files[name] = pd.DataFrame({"time_s": t, "position_m": pos})
        drops.append({"test_id": f"D{j + 1:02d}", "file": name, "kind": kind, "weight_n": drop_weights[j]})

    truth = {
        "source": "drilljax synth (identification.synthetic.make_lab_dataset)",
        "seed": seed,
        "parameters": {k: float(v) for k, v in p._asdict().items() if k != "perturbation"},
        "tool": run.tool,
        "applied_weights_n": weights,
        "duration_s": duration_s,
        "sample_rate_hz": 1.0 / (save_every * dt),
        "noise": dataclasses.asdict(noise),
        "torque_calibration": dataclasses.asdict(calibration),
        "drop_weights_n": drop_weights,
    }
    with outputs.output_set(out) as tmp:  # the dataset is written whole or not at all
        for name, frame in files.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            outputs.write_csv(tmp / name, frame)
        outputs.write_csv(tmp / "drilloff.csv", pd.DataFrame(manifest))
        outputs.write_csv(tmp / "drops.csv", pd.DataFrame(drops))
        outputs.write_json(tmp / "truth.json", truth)
        # only what was set (and the preset): derived keys such as the analysis window stay derived
        outputs.write_text(tmp / "rig.toml",
                           config.to_user_toml(["the rig these data were made with (drilljax synth)"]))
    return truth
