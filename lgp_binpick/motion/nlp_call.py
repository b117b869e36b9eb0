"""Calling a CasADi ``nlpsol`` so that Ctrl-C still stops the program.

CasADi checks for Python signals while IPOPT runs; on SIGINT, Python's handler raises ``KeyboardInterrupt``
inside that check, CasADi turns it into a C++ exception, IPOPT catches it and the call *returns* with
``return_status == "NonIpopt_Exception_Thrown"``, after a warning ``KeyboardInterruptException`` written to
``sys.stderr``. A caller that treats a failed solve as an expected planning failure (the round planner falls
back to its linear plan) then runs on, and the interrupt is lost: ``experiment`` ran all its episodes to the end
after a Ctrl-C. :func:`solve` notes the signal while the solver runs, holds back what CasADi writes to
``sys.stderr`` during the call (dropped on an interrupt: the command line prints its own one line; written out
afterwards otherwise) and raises ``KeyboardInterrupt`` after the call returns.
"""

from __future__ import annotations

import io
import signal
import sys
import threading
from typing import Any

#: The text of CasADi's warning when it absorbs Python's own ``KeyboardInterrupt`` (another SIGINT handler's
#: exception gives the same warning with its own text).
INTERRUPT_WARNING = "KeyboardInterruptException"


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

    stderr = sys.stderr
    held = io.StringIO()  # CasADi writes through sys.stderr: held back until the call has returned
    signal.signal(signal.SIGINT, note)
    sys.stderr = held
    try:
        sol = fn(**args)
    finally:
        sys.stderr = stderr
        signal.signal(signal.SIGINT, previous)
    if seen:  # what CasADi wrote is its warning about the interrupt: the command line says it in its own line
        raise KeyboardInterrupt
    stderr.write(held.getvalue())
    return sol
