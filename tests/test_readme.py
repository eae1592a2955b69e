"""The README's usage example runs as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_tick_example_runs(capsys):
    text = README.read_text()
    block = re.search(r"## One control tick\n\n```python\n(.*?)```", text, re.S)
    assert block, "the README lost its usage example"
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)
    cmd = namespace["cmd"]
    assert cmd.mode == "contact" and cmd.fault is None
    assert cmd.tau.shape == (7,)
    assert "contact" in capsys.readouterr().out


def test_readme_starts_with_the_two_commands():
    head = README.read_text().split("\n## ")[0]
    assert "make demo" in head and "make test" in head
