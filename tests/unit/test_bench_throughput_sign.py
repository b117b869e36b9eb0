"""``bench throughput --paired``'s sign test, against the binomial distribution it is built from."""

from __future__ import annotations

import pytest


def test_sign_test_against_the_binomial_distribution():
    from lgp_binpick.commands.bench_throughput import _sign_test

    assert _sign_test(0, 0) == 1.0
    assert _sign_test(0, 5) == pytest.approx(2 / 32)  # two-sided: both tails of Binomial(5, 1/2)
    assert _sign_test(1, 6) == pytest.approx(2 * (1 + 7) / 128)
    assert _sign_test(3, 3) == 1.0
