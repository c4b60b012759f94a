"""The plugin example of docs/plugin.md (the plugin's Python API) runs as written."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "plugin.md"


def test_plugin_example_runs(tmp_path, monkeypatch, capsys):
    text = DOC.read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(DOC), "exec"), {"__name__": "__doc_example__"})
    out = capsys.readouterr().out
    n = int(re.search(r"(\d+) ACC vehicles", out).group(1))
    assert n == 10  # the flow inserts 10 vehicles in 20 s, none has arrived after 60 s
