"""The mutation lists (``MUTATIONS.toml``, run by ``tools/mutate.py``) stay applicable: every
entry's old text occurs exactly once in its file and every test it names exists, so a refactor
that orphans an entry fails here at once instead of silently un-guarding the code."""

import importlib.util
import os
import sys

from support import ROOT


def load_tool():
    spec = importlib.util.spec_from_file_location("mutate_tool",
                                                  os.path.join(ROOT, "tools", "mutate.py"))
    tool = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = tool  # its dataclasses look themselves up there
    spec.loader.exec_module(tool)
    return tool


def test_every_mutation_entry_still_applies_and_names_real_tests():
    tool = load_tool()
    mutations = tool.load([])
    assert len(mutations) > 40
    assert tool.problems(mutations) == []


def test_a_stale_entry_is_found(tmp_path):
    tool = load_tool()
    code = tmp_path / "code.py"
    code.write_text("x = 1\nx = 1\ny = 2\n")
    lst = tmp_path / "MUTATIONS.toml"
    lst.write_text('''
[[mutation]]
name = "twice"
file = "code.py"
old = "x = 1"
new = "x = 2"
tests = ["tests/test_mutate.py"]

[[mutation]]
name = "gone"
file = "code.py"
old = "z = 3"
new = "z = 4"
tests = ["tests/test_mutate.py::test_that_is_not_there", "tests/test_nothing_here.py"]

[[mutation]]
name = "fine"
file = "code.py"
old = "y = 2"
new = "y = 3"
tests = ["tests/test_mutate.py::test_a_stale_entry_is_found"]
''')
    assert tool.problems(tool.load([lst])) == [
        f"'twice': old text found 2 times in {code}",
        f"'gone': old text found 0 times in {code}",
        "'gone': no test test_that_is_not_there in tests/test_mutate.py",
        "'gone': no test file tests/test_nothing_here.py",
    ]
