"""``lgp-binpick bench goals``: bad input is a one-line error with exit code 2, before anything is planned."""

from __future__ import annotations

import pytest

from lgp_binpick.cli import main


@pytest.mark.parametrize(("argv", "needle"), [
    (["bench", "goals", "--seeds", "-1"], "--seeds value must be an integer >= 0"),
])
def test_bad_seeds_are_one_line_errors(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lgp-binpick: error:") and needle in err[0]


def test_an_unknown_kind_lists_the_valid_ones(capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench", "goals", "--kind", "juggle"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "place_at_pose" in err and "handover" in err and "tray" in err
