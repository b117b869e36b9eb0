"""The README and docs/: short, the quick start is the example CI runs, and every relative link resolves."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
PAGES = [README, ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_the_readme_is_at_most_250_lines():
    assert len(README.read_text().splitlines()) <= 250


def test_the_readme_quick_start_is_the_code_of_example_09():
    readme = README.read_text()
    quick = readme.split("## Quick start", 1)[1]
    block = re.search(r"```python\n(.*?)```", quick, flags=re.S).group(1)
    example = (ROOT / "examples" / "09_quick_start.py").read_text()
    body = example.split("# --- quick start (README.md shows the lines from here to the end marker) ---\n", 1)[1]
    body = textwrap.dedent(body.split("    # --- end of the quick start ---", 1)[0])
    code = [line for line in block.splitlines() if line.strip() and not line.startswith(("import", "from"))]
    assert code == [line for line in body.splitlines() if line.strip()]
    assert "import lgp_binpick as lb" in block and "import lgp_binpick as lb" in example
    loop_block = re.findall(r"```python\n(.*?)```", quick, flags=re.S)[1]
    loop = example.split("# --- the whole loop (README.md shows the lines from here to the end marker) ---\n", 1)[1]
    loop = textwrap.dedent(loop.split("    # --- end of the whole loop ---", 1)[0])
    assert loop_block.split() == loop.split()


def test_the_reproducibility_section_says_what_the_seed_decides():
    text = " ".join(README.read_text().split("## Reproducibility", 1)[1].split("\n## ", 1)[0].split())
    assert text == ("The seed, and nothing else, decides a record: the same command with the same seed gives the same "
                    "record (its `fingerprint`) on any machine, with any number of threads and under any load. "
                    "Timings (`*_ms`, `wall_s`) are measurements and do not reproduce.")


def test_every_relative_link_of_the_readme_and_docs_resolves():
    missing = []
    for page in PAGES:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            if not (page.parent / target).exists():
                missing.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not missing, missing
