"""Calling a CasADi ``nlpsol`` so that Ctrl-C still stops the program.

CasADi checks for Python signals while IPOPT runs; on SIGINT, Python's handler raises ``KeyboardInterrupt``
inside that check, CasADi turns it into a C++ exception, IPOPT catches it and the call *returns* with
``return_status == "NonIpopt_Exception_Thrown"`` (a CasADi warning ``KeyboardInterruptException`` is the only
trace). A caller that treats a failed solve as an expected planning failure (the round planner falls back to
its linear plan) then runs on, and the interrupt is lost: ``experiment`` ran all its episodes to the end after
a Ctrl-C. :func:`solve` notes the signal while the solver runs and raises ``KeyboardInterrupt`` after it
returns.
"""

from __future__ import annotations

import signal
import threading
from typing import Any


def solve(fn: Any, **args) -> dict:
    """``fn(**args)`` (a CasADi ``nlpsol`` Function); raises ``KeyboardInterrupt`` if SIGINT arrived during the
    call. Outside the main thread (where no handler can be installed) it is the plain call."""
    if threading.current_thread() is not threading.main_thread():
        return fn(**args)
    previous = signal.getsignal(signal.SIGINT)
    seen = []

    def note(signum, frame):
        seen.append(signum)
        if callable(previous):
            previous(signum, frame)  # Python's default raises KeyboardInterrupt, which CasADi absorbs
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, note)
    try:
        sol = fn(**args)
    finally:
        signal.signal(signal.SIGINT, previous)
    if seen:
        raise KeyboardInterrupt
    return sol
