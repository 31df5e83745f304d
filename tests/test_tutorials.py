"""The tutorials' Python blocks run as written, in order, from the repository root."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name, min_blocks", [("your-own-arm.md", 4), ("estimate-from-logs.md", 4)])
def test_tutorial_blocks_run(monkeypatch, name, min_blocks):
    monkeypatch.chdir(ROOT)
    text = (ROOT / "docs" / "tutorials" / name).read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= min_blocks
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"{name} block {i + 1}", "exec"), namespace)
