"""The test folders have no ``__init__.py`` (pytest's default ``rootdir``-relative import): two test modules with
the same file name in ``tests/unit`` and ``tests/integration`` would make the collection of the whole suite
(``make test``: ``pytest tests``) fail with an import-file-mismatch error, though each folder passes alone."""

from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]


def test_test_module_names_are_unique_across_folders():
    names = Counter(p.name for p in TESTS.rglob("test_*.py"))
    clashes = sorted(n for n, k in names.items() if k > 1)
    assert not clashes, f"test modules with the same file name in two folders (rename one): {clashes}"
