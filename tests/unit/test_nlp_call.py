"""Ctrl-C during an IPOPT solve: CasADi absorbs the interrupt (the call returns, ``NonIpopt_Exception_Thrown``),
:func:`lgp_binpick.motion.nlp_call.solve` raises ``KeyboardInterrupt`` after the call. The signal is sent from
IPOPT's own iteration callback (its third iteration), so it arrives inside the solve, whatever the machine's speed."""

import os
import signal

import casadi as cs
import pytest

from lgp_binpick.motion.nlp_call import solve


class _SigintAt(cs.Callback):
    """IPOPT iteration callback that sends this process SIGINT at iteration ``at``."""

    def __init__(self, nx: int, ng: int, at: int):
        cs.Callback.__init__(self)
        self.nx, self.ng, self.at, self.calls = nx, ng, at, 0
        self.construct("sigint_at", {})

    def get_n_in(self):
        return cs.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return cs.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = cs.nlpsol_out(i)
        if n in ("f",):
            return cs.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return cs.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return cs.Sparsity.dense(self.ng)
        return cs.Sparsity(0, 0)

    def eval(self, arg):
        self.calls += 1
        if self.calls == self.at:
            os.kill(os.getpid(), signal.SIGINT)
        return [0]


def _solver(cb=None):
    x = cs.SX.sym("x", 20)
    f = cs.sum1((x[1:] - x[:-1] ** 2) ** 2) + cs.sum1((1 - x) ** 2)  # Rosenbrock: dozens of iterations
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    if cb is not None:
        opts["iteration_callback"] = cb
    return cs.nlpsol("rosen", "ipopt", {"x": x, "f": f}, opts)


def test_casadi_absorbs_the_interrupt_and_solve_raises_it():
    cb = _SigintAt(20, 0, at=3)
    fn = _solver(cb)
    previous = signal.getsignal(signal.SIGINT)
    fn(x0=[-1.2] * 20)  # the plain call: the interrupt is absorbed, the solve returns
    assert fn.stats()["return_status"] != "Solve_Succeeded" and cb.calls >= 3
    cb.calls = 0
    with pytest.raises(KeyboardInterrupt):
        solve(fn, x0=[-1.2] * 20)
    assert signal.getsignal(signal.SIGINT) is previous  # the handler is restored


def test_solve_without_an_interrupt_is_the_plain_call():
    fn = _solver()
    sol = solve(fn, x0=[-1.2] * 20)
    assert fn.stats()["return_status"] == "Solve_Succeeded"
    assert float(cs.mmax(cs.fabs(sol["x"] - 1))) < 1e-6
