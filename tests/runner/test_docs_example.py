"""The plugin example of README.md (section "Plugin API") runs as written."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "README.md"


def test_plugin_example_runs(tmp_path, monkeypatch, capsys):
    text = DOC.read_text()
    section = text[text.index("### Plugin API") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(DOC), "exec"), {"__name__": "__doc_example__"})
    out = capsys.readouterr().out
    n = int(re.search(r"(\d+) ACC vehicles", out).group(1))
    assert n == 10  # the flow inserts 10 vehicles in 20 s, none has arrived after 60 s
