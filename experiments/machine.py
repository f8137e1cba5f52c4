"""Load checks shared by the benchmarks: the machine is shared, so they wait for idle CPUs."""

from __future__ import annotations

import random
import time
from pathlib import Path


def cpu_busy_fraction(interval_s: float = 2.0):
    """System-wide busy fraction of all CPUs over ``interval_s`` (from /proc/stat; None elsewhere)."""
    def sample():
        fields = [float(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        return sum(fields), fields[3] + (fields[4] if len(fields) > 4 else 0.0)

    try:
        total0, idle0 = sample()
        time.sleep(interval_s)
        total1, idle1 = sample()
    except (OSError, ValueError, IndexError):
        return None
    return 1.0 - (idle1 - idle0) / max(total1 - total0, 1e-9)


def wait_until_idle(max_wait_s: float, threshold: float = 0.15, quiet: bool = False) -> dict:
    """Wait (at most ``max_wait_s``) for three 2-s samples with the CPUs under ``threshold`` busy.

    The machine is shared: another process on the 2 cores halves the map's throughput.
    """
    t0 = time.perf_counter()
    calm, busy = 0, None
    while time.perf_counter() - t0 < max_wait_s:
        busy = cpu_busy_fraction()
        if busy is None:
            break
        calm = calm + 1 if busy < threshold else 0
        if calm >= 3:
            # Other benchmarks wait for idle CPUs too: pause a random while and look again, so
            # that two waiting benchmarks do not start together and spoil each other's figures.
            time.sleep(random.uniform(5.0, 20.0))
            busy = cpu_busy_fraction()
            if busy is not None and busy < threshold:
                break
            calm = 0
        if not quiet and calm == 0:
            print(f"  waiting for an idle machine: CPUs {100 * busy:.0f} % busy", flush=True)
    return {"waited_s": time.perf_counter() - t0, "cpu_busy_fraction_at_start": busy}
