"""Bad input on the episode commands is a one-line error with exit code 2; experiment folders stay honest
(a fresh run refuses an earlier run's folder or clears it with --force, --resume needs a journal, Ctrl-C
stops the run with one line)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lgp_binpick.cli import main
from lgp_binpick.experiments.runner import JOURNAL, OUTPUTS

ROOT = Path(__file__).resolve().parents[2]

#: the smallest experiment: one policy, small bins, the kinematic world and the oracle's grasps
TINY = ["experiment", "centred", "--policies", "kinematic", "--n-objects", "2", "--max-rounds", "2",
        "--executor", "kinematic", "--grasps", "oracle", "--no-progress"]


def _one_line_error(capsys, argv: list[str]) -> str:
    """Run the CLI on ``argv``; assert exit code 2 and a single ``lgp-binpick: error:`` line; return it."""
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (argv, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lgp-binpick: error: "), (argv, err)
    return lines[0]


@pytest.mark.parametrize(("argv", "names"), [
    (["clear", "--seed", "-1"], ["--seed", ">= 0", "-1"]),
    (["clear", "--trial", "-2"], ["--trial", ">= 0"]),
    (["clear", "--n-objects", "0"], ["n_objects", ">= 1"]),
    (["clear", "--n-objects", "-3"], ["n_objects", ">= 1"]),
    (["clear", "--max-rounds", "0"], ["max_rounds", ">= 1"]),
    (["clear", "--max-rounds", "-1"], ["max_rounds", ">= 1"]),
    (["clear", "--threads", "0"], ["threads", ">= 1"]),
    (["clear", "--threads", "-2"], ["threads", ">= 1"]),
    (["clear", "--dtype", "fp16"], ["'fp16'", "bf16, fp32"]),
    (["clear", "--dtype", "auto"], ["'auto'", "bf16, fp32"]),
    (["demo", "--seed", "-1"], ["--seed", ">= 0"]),
    (["demo", "--threads", "0"], ["threads", ">= 1"]),
    (["demo", "--dtype", "int8"], ["'int8'", "bf16, fp32"]),
    (["experiment", "centred", "--bins", "0"], ["--bins", ">= 1", "0"]),
    (["experiment", "centred", "--bins", "-1"], ["--bins", ">= 1", "-1"]),
    (["experiment", "centred", "--trials", "0"], ["--trials", ">= 1"]),
    (["experiment", "centred", "--trials", "-4"], ["--trials", ">= 1"]),
    (["experiment", "centred", "--workers", "0"], ["--workers", ">= 1"]),
    (["experiment", "centred", "--workers", "-1"], ["--workers", ">= 1"]),
    (["experiment", "centred", "--max-rounds", "0"], ["--max-rounds", ">= 1"]),
    (["experiment", "centred", "--n-objects", "-1"], ["--n-objects", ">= 1"]),
    (["experiment", "centred", "--threads", "0"], ["threads", ">= 1"]),
    (["experiment", "centred", "--dtype", "half"], ["'half'", "bf16, fp32"]),
])
def test_bad_episode_options_are_one_line_errors(capsys, tmp_path, argv, names):
    """Each bad value is refused before anything runs or is written, in one line that names the option (or
    the setting) and what is valid."""
    out = tmp_path / "out"
    where = ["--out", str(out)] if argv[0] in ("experiment", "demo") else []
    extra = ["--grasps", "oracle", "--executor", "kinematic", "--no-progress"] if argv[0] == "clear" else []
    line = _one_line_error(capsys, argv + where + extra)
    for n in names:
        assert n in line, line
    assert not out.exists()  # refused before the folder was made


def test_out_naming_a_file_is_refused(capsys, tmp_path):
    f = tmp_path / "results"
    f.write_text("mine")
    for out in (f, f / "sub"):  # the file itself, or a folder under it
        line = _one_line_error(capsys, [*TINY, "--bins", "1", "--trials", "1", "--out", str(out)])
        assert str(out) in line and ("is a file" in line or "cannot make the folder" in line)
    line = _one_line_error(capsys, ["demo", "--n-objects", "2", "--out", str(f)])
    assert str(f) in line and "is a file" in line
    assert f.read_text() == "mine"


def test_a_fresh_experiment_refuses_an_earlier_runs_folder_and_force_clears_it(capsys, tmp_path):
    """An earlier run's outputs (here one of another experiment's plots too) are not left beside a new run's:
    without --force the run is refused and nothing changes; with it they are removed first (other files are
    kept) and the new journal holds only the new run's episodes."""
    out = tmp_path / "run"
    assert main([*TINY, "--bins", "1", "--trials", "2", "--out", str(out)]) == 0
    capsys.readouterr()
    assert len((out / JOURNAL).read_text().splitlines()) == 2
    (out / "cycle_ms.png").write_bytes(b"a four-arm plot")  # an output the centred experiment does not write
    (out / "notes.txt").write_text("not an output")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    line = _one_line_error(capsys, [*TINY, "--bins", "1", "--trials", "1", "--out", str(out)])
    assert "--force" in line and "--resume" in line and "results.json" in line and "cycle_ms.png" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert main([*TINY, "--bins", "1", "--trials", "1", "--out", str(out), "--force"]) == 0
    capsys.readouterr()
    assert not (out / "cycle_ms.png").exists() and (out / "notes.txt").read_text() == "not an output"
    assert len((out / JOURNAL).read_text().splitlines()) == 1
    res = json.loads((out / "results.json").read_text())
    assert res["meta"]["trials"] == 1 and res["policies"]["kinematic"]["episodes"] == 1
    assert (res["meta"]["threads"], res["meta"]["dtype"]) == (1, "fp32")
    assert set(OUTPUTS) >= {p.name for p in out.iterdir()} - {"notes.txt"}
    # --resume and --force together contradict each other
    line = _one_line_error(capsys, [*TINY, "--bins", "1", "--trials", "1", "--out", str(out), "--force", "--resume"])
    assert "--resume" in line and "--force" in line


def test_resume_without_a_journal_says_so(capsys, tmp_path):
    for out in (tmp_path / "missing", tmp_path):
        line = _one_line_error(capsys, [*TINY, "--bins", "1", "--trials", "1", "--out", str(out), "--resume"])
        assert "--resume" in line and "no journal" in line and JOURNAL in line
    assert not (tmp_path / "missing").exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_stops_an_experiment_with_one_line_and_resume_finishes_it(tmp_path, workers):
    """SIGINT to the process group (what Ctrl-C in a terminal sends, workers included) while the episodes run:
    the run ends at once with a non-zero code and one line that counts the journal's episodes, no traceback,
    and no process of the group left; --resume then runs the rest."""
    out = tmp_path / "run"
    bins, trials = 3, 2
    cmd = [sys.executable, "-m", "lgp_binpick", *TINY, "--bins", str(bins), "--trials", str(trials),
           "--workers", str(workers), "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
                         start_new_session=True)
    journal = out / JOURNAL
    deadline = time.monotonic() + 240
    while not (journal.is_file() and journal.read_text().count("\n") >= 1):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < deadline, "no episode finished"
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    done = journal.read_text().count("\n")
    assert p.returncode != 0 and 1 <= done < bins * trials
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert stderr.strip().splitlines() == [
        f"lgp-binpick: interrupted after {done} of {bins * trials} episodes; rerun with --resume"], stderr
    assert stdout == "" and not (out / "results.json").exists()
    with pytest.raises(ProcessLookupError):  # no worker outlived the run
        os.killpg(p.pid, 0)
    again = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert again.returncode == 0, again.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["meta"]["resumed_episodes"] == done and res["policies"]["kinematic"]["episodes"] == bins * trials
