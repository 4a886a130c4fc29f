"""Progress of the dynamic and hybrid solves in the log, and the steady-state advice.

The local-inertial loops (:func:`hydrorisk_gis.kernels.shallow_water.run_local_inertial`
about once a second of wall time, :func:`~hydrorisk_gis.ops.wft.dynamic_tiled.run_local_inertial_tiled`
after every super-step) call ``progress(simulated_s, steps, outflow_over_rain)``;
:class:`SolverProgress` is that callback: it logs, at most every
:data:`PROGRESS_EVERY_S` of wall time, the simulated time, the steps per second of
wall time since the last line, and how far the run is:

- to steady state: the run stops when outflow / rain stays within ``steady_tol`` of
  1 (``kernels.shallow_water.RunLedger``); the line gives
  ``100·max(0, 1 − |1 − outflow/rain|)`` % and the share of the ``max_simulated_s``
  cap used;
- for a fixed ``--duration-s``: the share of it simulated.

:func:`not_steady_advice` is the one sentence that tells a user which options end
a run that did not reach steady state, spelled as the CLI and the config spell them.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Callable

log = logging.getLogger(__name__)

#: A progress line at most this often (s of wall time). The untiled kernel calls back
#: about once a second, so lines come 9–10 s apart on a long run (issue 9: "at least
#: every 10 s").
PROGRESS_EVERY_S = 9.0

#: The options that bound a run to steady state, as ``hydrorisk wft`` and the config spell them.
STEADY_OPTIONS = {"max_simulated_s": ("--max-simulated-s", "wft.max_simulated_s"),
                  "steady_tol": ("--steady-tol", "wft.steady_tol")}


def not_steady_advice(*, max_simulated_s: float, steady_tol: float) -> str:
    """What to change when a run to steady state stopped at its cap (the options as spelled)."""
    (cap_cli, cap_key), (tol_cli, tol_key) = STEADY_OPTIONS["max_simulated_s"], STEADY_OPTIONS["steady_tol"]
    return (f"raise {cap_cli} (config {cap_key}, now {max_simulated_s:g} s) or loosen {tol_cli} (config {tol_key}, "
            f"now {steady_tol:g}), or give --duration-s to run a fixed time")


def steady_share(outflow_over_rain: float) -> float:
    """How far a run is to steady state (%, 0–100): ``100·max(0, 1 − |1 − outflow/rain|)``;
    NaN without rain."""
    if not math.isfinite(outflow_over_rain):
        return float("nan")
    return 100.0 * max(0.0, 1.0 - abs(1.0 - outflow_over_rain))


class SolverProgress:
    """A ``progress(simulated_s, steps, outflow_over_rain)`` callback that logs a line at
    most every *every_s* seconds of wall time.

    Parameters
    ----------
    label : str
        Start of each line (e.g. ``"dynamic"``, ``"hybrid window 2/5"``).
    duration_s : float or None
        The run's fixed duration (s); None: to steady state.
    max_simulated_s : float
        Cap on the simulated time of a run to steady state (s).
    steady_tol : float
        Tolerance of the steady-state test (relative).
    every_s : float, optional
        Wall seconds between lines (default :data:`PROGRESS_EVERY_S`).
    clock : callable, optional
        Wall clock in seconds (default ``time.perf_counter``; tests pass their own).
    """

    def __init__(self, label: str, *, duration_s: float | None, max_simulated_s: float, steady_tol: float,
                 every_s: float | None = None, clock: Callable[[], float] = time.perf_counter):
        self.label = label
        self.duration_s = duration_s
        self.max_simulated_s = float(max_simulated_s)
        self.steady_tol = float(steady_tol)
        self.every_s = PROGRESS_EVERY_S if every_s is None else float(every_s)
        self.clock = clock
        self._last_wall = clock()
        self._last_steps = 0
        self.lines = 0

    def __call__(self, simulated_s: float, steps: int, outflow_over_rain: float) -> None:
        now = self.clock()
        elapsed = now - self._last_wall
        if elapsed < self.every_s:
            return
        rate = (steps - self._last_steps) / elapsed if elapsed > 0 else float("nan")
        self._last_wall, self._last_steps = now, steps
        self.lines += 1
        log.info("%s: %s", self.label, self.describe(simulated_s, steps, outflow_over_rain, rate))

    def describe(self, simulated_s: float, steps: int, outflow_over_rain: float, steps_per_s: float) -> str:
        """One progress line (without the label)."""
        head = f"{simulated_s:.1f} s simulated, {steps} steps ({steps_per_s:.0f} steps/s)"
        if self.duration_s is not None:
            return f"{head}, {100.0 * simulated_s / self.duration_s:.0f} % of --duration-s {self.duration_s:g} s"
        return (f"{head}, outflow/rain {outflow_over_rain:.4f}: {steady_share(outflow_over_rain):.1f} % of the way "
                f"to steady state (within {self.steady_tol:g} of 1), {100.0 * simulated_s / self.max_simulated_s:.0f} "
                f"% of the {self.max_simulated_s:g} s cap")
