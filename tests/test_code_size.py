"""The experiments code stays within issue 48's sizes: no module over 600 lines, no function over
60 (``scripts/code_size.py``; the total is checked there, with ``--total``)."""

import glob
import os

import pytest
from conftest import load_script

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _code_size():
    return load_script("code_size")


def _modules() -> list:
    return sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, "experiments", "*.py")))


@pytest.mark.parametrize("path", _modules())
def test_an_experiments_module_is_within_the_module_and_function_limits(path):
    assert _code_size().check([os.path.join(ROOT, path)], module=600, function=60) == []


def test_the_size_check_finds_a_long_module_and_a_long_function(tmp_path):
    code_size = _code_size()
    body = "\n".join(f"    x{i} = {i}" for i in range(61))
    long = tmp_path / "long.py"
    long.write_text(f"class A:\n    def method(self):\n{body.replace('    ', '        ')}\n\n\ndef short():\n    pass\n")
    problems = code_size.check([str(long)], module=50, function=60)
    assert problems == [f"{long}: 67 lines > 50", f"{long}: A.method has 62 lines > 60"]
    assert code_size.check([str(long)], module=100, function=62) == []
    assert code_size.check([str(long)], module=100, function=62, total=66) == ["total: 67 lines > 66"]
    assert code_size.main([str(long), "--module", "100", "--function", "62"]) == 0
    assert code_size.main([str(long)]) == 1
