"""The tutorial's Python blocks run as written, in order, from the repository root."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_tutorial_blocks_run(monkeypatch):
    monkeypatch.chdir(ROOT)
    text = (ROOT / "docs" / "tutorials" / "your-own-arm.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 4
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"your-own-arm.md block {i + 1}", "exec"), namespace)
