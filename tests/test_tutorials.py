"""The tutorials run as written: every shell line, in order, exactly as printed, in an empty folder.

Each ```sh block runs as one bash script (``set -euo pipefail``) in a fresh temporary folder
with ``adaptarm`` on the PATH (this checkout's ``src/``); each ```python block runs in the
same folder, in document order, and must not write files (every file a command needs comes
from a printed line). Every ``--out PATH`` a printed line names must exist afterwards.
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("*.md"))
FENCE = re.compile(r"^```([\w-]*)\n(.*?)^```", flags=re.S | re.M)


def blocks(text: str) -> list[tuple[str, str]]:
    return [(lang, body) for lang, body in FENCE.findall(text)]


def _adaptarm_on_path(tmp_path: Path) -> dict:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "adaptarm"
    exe.write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} -m adaptarm.cli "$@"\n')
    exe.chmod(0o755)
    env = dict(os.environ)
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env["MPLBACKEND"] = "Agg"
    return env


def _files(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file()}


def test_every_tutorial_block_is_a_shell_or_python_block():
    for path in TUTORIALS:
        for lang, body in blocks(path.read_text()):
            assert lang in ("sh", "python", "text", "toml"), f"{path.name}: untagged block {body[:60]!r}"
            if lang in ("text", "toml"):
                assert not re.search(r"^\s*adaptarm ", body, flags=re.M), f"{path.name}: a command outside sh"


@pytest.mark.parametrize("path", TUTORIALS, ids=[p.name for p in TUTORIALS])
def test_tutorial_runs_as_printed(path, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    env = _adaptarm_on_path(tmp_path)
    monkeypatch.chdir(work)
    shell_lines: list[str] = []
    namespace: dict = {}
    for i, (lang, body) in enumerate(blocks(path.read_text())):
        if lang == "sh":
            shell_lines += body.splitlines()
            res = subprocess.run(
                ["bash", "-c", "set -euo pipefail\n" + body],
                cwd=work,
                env=env,
                capture_output=True,
                text=True,
                timeout=900,
            )
            assert res.returncode == 0, (
                f"{path.name} block {i + 1}:\n{body}\n{res.stdout[-2000:]}\n{res.stderr}"
            )
        elif lang == "python":
            before = _files(work)
            exec(compile(body, f"{path.name} block {i + 1}", "exec"), namespace)
            assert _files(work) == before, f"{path.name} block {i + 1} writes files: put that in a shell line"
    commands = [line for line in shell_lines if line.startswith("adaptarm ")]
    assert len(commands) >= 3, path.name
    for line in commands:
        words = shlex.split(line)
        if "--out" in words:
            out = work / words[words.index("--out") + 1]
            assert out.exists(), f"{path.name}: {line!r} wrote no {out.name}"
