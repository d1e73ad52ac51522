"""The host loop: the one loop of ``msk run``, ``msk collect`` and the tests that drive a backend.

Every high-level period ``k`` (``n_periods`` of them, the time limit):

1. the deferred Ctrl-C is checked (:mod:`msk.core.interrupt`: the loop ends here, between two periods,
   never inside a log write or a bus exchange);
2. ``step(k, meas)`` does the period's work on the newest measurement (the controller's high-level step,
   the simulated hand) and returns the setpoints to command, or None to hold the last ones;
   the backend is commanded; the time from the call to the command is the period's step latency [s];
3. ``record(k, meas, latency)`` writes the period's row (the run log: the state at the period's start and
   the command), then ``guard(k, meas)`` may end the job (a :class:`~msk.core.errors.FaultError`);
4. the backend advances one period (the injections due fire, faults are detected) and
   ``after(k, meas)`` sees the new measurement (a session sample, progress).

The backend is started (``start()``: bring-up, the low-level law) inside the loop's protection and shut
down (motors off) when it ends, however it ends: completed, interrupted (Ctrl-C) or a fault
(:class:`~msk.backend.faults.Fault`, its times counted from the first measurement).  With ``gc_free`` the
garbage collector does not run inside the loop (its objects are freed by reference counting; cycles are
collected when it ends).  With ``cpu_time`` the loop also records each period's step as the thread's CPU time
[s] (``time.thread_time``: the step's own work, without the time the thread spent preempted; a diagnostic,
its clock reads add about a microsecond to the step latency).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from msk.backend.backend import Backend, Measurement
from msk.backend.faults import Fault
from msk.core.errors import FaultError
from msk.core.interrupt import DeferredInterrupt

#: ``step(k, meas)``: the setpoints (m x S or (m,)) to command in period ``k``, or None to hold them
StepFn = Callable[[int, Measurement], "np.ndarray | None"]


@dataclass
class LoopOutcome:
    """How a host loop ended: ``exit_reason`` (completed, interrupted, fault), the fault (times from
    ``t0``), the periods whose row was recorded, the robot time of the first measurement ``t0`` [s], the
    robot time run ``duration`` [s], the wall time [s] and the step latency [s] of each recorded period."""

    exit_reason: str
    fault: Fault | None
    periods: int
    t0: float
    duration: float
    wall_time: float
    latencies: np.ndarray
    cpu_latencies: np.ndarray | None = None


def host_loop(backend: Backend, start: Callable[[], Measurement], n_periods: int, step: StepFn | None = None,
              record: Callable[[int, Measurement, float], None] | None = None,
              guard: Callable[[int, Measurement], None] | None = None,
              after: Callable[[int, Measurement], None] | None = None,
              ctrl_c: DeferredInterrupt | None = None, gc_free: bool = True, cpu_time: bool = False) -> LoopOutcome:
    """Run ``n_periods`` high-level periods of ``backend`` (see module docstring).  ``start`` starts and
    configures the backend and returns its first measurement; ``ctrl_c`` a deferred interrupt the caller
    already holds (for one that also covers its own clean-up), else the loop defers Ctrl-C itself."""
    own_interrupt = ctrl_c is None
    interrupt = DeferredInterrupt().__enter__() if ctrl_c is None else ctrl_c
    latencies = np.zeros(max(int(n_periods), 0))
    cpu = np.zeros(latencies.shape[0]) if cpu_time else None
    exit_reason, fault = "completed", None
    t0 = duration = 0.0
    done = 0
    wall0 = time.perf_counter()
    gc_was_enabled = gc.isenabled()
    if gc_free:
        gc.collect()
        gc.freeze()
        gc.disable()
    try:
        meas = start()
        t0 = meas.t
        for k in range(n_periods):
            interrupt.check()
            if cpu is not None:
                ctic = time.thread_time()
            tic = time.perf_counter()
            setpoint = step(k, meas) if step is not None else None
            if setpoint is not None:
                backend.command(setpoint)
            latencies[k] = time.perf_counter() - tic
            if cpu is not None:
                cpu[k] = time.thread_time() - ctic
            if record is not None:
                record(k, meas, float(latencies[k]))
            done = k + 1
            if guard is not None:
                guard(k, meas)
            meas = backend.step()
            duration = meas.t - t0
            if after is not None:
                after(k, meas)
    except KeyboardInterrupt:
        exit_reason = "interrupted"
    except FaultError as e:
        exit_reason = "fault"
        fault = Fault.from_error(e).since(t0)
    finally:
        try:
            if gc_free:
                if gc_was_enabled:
                    gc.enable()
                gc.unfreeze()
            backend.shutdown()
        finally:
            if own_interrupt:
                interrupt.__exit__()
    return LoopOutcome(exit_reason, fault, done, t0, duration, time.perf_counter() - wall0, latencies[:done],
                       None if cpu is None else cpu[:done])
