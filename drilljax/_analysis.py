"""Post-processing of trajectories: tables, eq. 5.6 detrending, spectra."""

from __future__ import annotations

import numpy as np
import pandas as pd

# Column names of timeseries.csv, with units (SPEC §6).
COLUMNS = {
    "t": "time_s",
    "theta": "theta_rad",
    "omega": "omega_rad_s",
    "u": "u_m",
    "v": "v_m_s",
    "depth_of_cut": "depth_of_cut_m",
    "wob": "wob_n",
    "tob": "tob_nm",
    "v_top": "v_top_m_s",
    "tool_compression": "tool_compression_m",
    "head_position": "head_position_m",
}


def trajectory_frame(trajectory) -> pd.DataFrame:
    """The decimated series as a DataFrame with unit-suffixed columns (variant-2 extras if present)."""
    data = {}
    for field, column in COLUMNS.items():
        values = getattr(trajectory, field)
        if values is not None:
            data[column] = np.asarray(values)
    return pd.DataFrame(data)


def axial_vibration(t, u, rop_m_s=None):
    """Bit axial vibration, eq. 5.6: U_vib = t ROP_avg - U [m].

    ``rop_m_s`` defaults to the least-squares slope of U(t). A constant offset is
    removed too, so the signal has zero mean.
    """
    t = np.asarray(t, float)
    u = np.asarray(u, float)
    if rop_m_s is None:
        rop_m_s = np.polyfit(t, u, 1)[0]
    vib = t * rop_m_s - u
    return vib - vib.mean()


def amplitude_spectrum(signal, dt_s):
    """One-sided amplitude spectrum (frequencies [Hz], amplitudes in signal units).

    Resolution is 1/(N dt) Hz: the acquisition time alone fixes it (thesis §5.4.2).
    """
    x = np.asarray(signal, float)
    n = x.size
    spectrum = np.abs(np.fft.rfft(x - x.mean())) * 2.0 / n
    return np.fft.rfftfreq(n, dt_s), spectrum


def dominant_frequency(signal, dt_s, min_hz: float = 0.5):
    """Frequency [Hz] of the largest spectral peak above ``min_hz``."""
    freq, amp = amplitude_spectrum(signal, dt_s)
    mask = freq >= min_hz
    return float(freq[mask][np.argmax(amp[mask])])
