"""The tutorial's snippets run as they stand in docs/tutorial.md, in order, in one session."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def python_blocks(path: Path) -> list[str]:
    """The ```python blocks of a Markdown file, in order."""
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_the_tutorial_runs(tmp_path):
    blocks = python_blocks(ROOT / "docs" / "tutorial.md")
    assert len(blocks) >= 5
    script = tmp_path / "tutorial.py"
    script.write_text("\n\n".join(blocks))
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-4000:]
    lines = p.stdout.splitlines()
    # the presets resolve to the default config, the same seed gives the same fingerprint, MuJoCo confirms the goal
    assert lines.count("True") == 3 and lines[-1] == "True", lines
    assert any(line.startswith("optimised: success") for line in lines)
    # section 6: the place goal's nine phases, planned (objects checked), executed and scored in MuJoCo
    assert "('approach', 'descend', 'grasp', 'lift', 'transfer', 'lower', 'release', 'retreat', 'home')" in lines
    assert any(line.startswith("success ") for line in lines)
    assert any(line.startswith("goal reached (measured in MuJoCo)") for line in lines)
