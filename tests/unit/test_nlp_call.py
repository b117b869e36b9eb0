"""Ctrl-C during an IPOPT solve: CasADi absorbs the interrupt (the call returns ``NonIpopt_Exception_Thrown``
after a warning on stderr), :func:`lgp_binpick.motion.nlp_call.solve` raises ``KeyboardInterrupt`` after the call,
without the warning. The signal is sent from the objective's own evaluation (its fifth), so it arrives inside the
solve whatever the machine's speed."""

import os
import signal

import casadi as cs
import pytest

from lgp_binpick.motion.nlp_call import INTERRUPT_WARNING, solve


class _Rosenbrock(cs.Callback):
    """The Rosenbrock function of 20 variables, evaluated in Python; sends this process SIGINT at evaluation ``at``
    (None: never)."""

    def __init__(self, at: int | None):
        cs.Callback.__init__(self)
        self.at, self.calls = at, 0
        self.construct("rosenbrock", {"enable_fd": True})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return cs.Sparsity.dense(20)

    def get_sparsity_out(self, i):
        return cs.Sparsity.scalar()

    def eval(self, arg):
        self.calls += 1
        if self.calls == self.at:
            os.kill(os.getpid(), signal.SIGINT)
        x = arg[0]
        return [cs.sumsqr(x[1:] - x[:-1] ** 2) + cs.sumsqr(1 - x)]


def _solver(f):
    x = cs.MX.sym("x", 20)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.hessian_approximation": "limited-memory"}
    return cs.nlpsol("rosen", "ipopt", {"x": x, "f": f(x)}, opts)


def test_casadi_absorbs_the_interrupt_and_solve_raises_it(capsys):
    f = _Rosenbrock(at=5)
    fn = _solver(f)
    previous = signal.getsignal(signal.SIGINT)
    fn(x0=[-1.2] * 20)  # the plain call: the interrupt is absorbed, the solve returns
    assert fn.stats()["return_status"] == "NonIpopt_Exception_Thrown" and f.calls == 5
    assert INTERRUPT_WARNING in capsys.readouterr().err
    f.calls = 0
    with pytest.raises(KeyboardInterrupt):
        solve(fn, x0=[-1.2] * 20)
    assert f.calls == 5 and INTERRUPT_WARNING not in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is previous  # the handler is restored


def test_solve_without_an_interrupt_is_the_plain_call():
    x = cs.SX.sym("x", 20)
    f = cs.sumsqr(x[1:] - x[:-1] ** 2) + cs.sumsqr(1 - x)
    fn = cs.nlpsol("rosen_sx", "ipopt", {"x": x, "f": f}, {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    sol = solve(fn, x0=[-1.2] * 20)
    assert fn.stats()["return_status"] == "Solve_Succeeded"
    assert float(cs.mmax(cs.fabs(sol["x"] - 1))) < 1e-6
