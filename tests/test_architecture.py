"""The layered house: the import contract holds and bites, the root is only the facade, functions stay short."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from support.layers import layer_folders

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "adaptarm"
LINT = Path(sys.executable).with_name("lint-imports")


# lint-imports on the tree found on PYTHONPATH: an editable install's import hook (which maps
# `adaptarm` to this checkout ahead of sys.path) is dropped first, so a copy can be linted.
_LINT = (
    "import sys\n"
    "sys.meta_path[:] = [f for f in sys.meta_path if not type(f).__module__.startswith('_editable')]\n"
    "from importlinter.cli import lint_imports_command\n"
    "sys.argv[0] = 'lint-imports'\n"
    "sys.exit(lint_imports_command())\n"
)


def _lint(src_root: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = {"PATH": str(LINT.parent), "PYTHONPATH": str(src_root)}
    return subprocess.run(
        [sys.executable, "-c", _LINT, str(cwd / "pyproject.toml"), "--no-cache"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
    )


def test_the_layer_contracts_hold():
    res = _lint(ROOT / "src", ROOT)
    assert res.returncode == 0, res.stdout[-3000:]
    assert "3 kept, 0 broken" in res.stdout


NATIVE_CONTRACT = "only sim.native and output.native_csv import adaptarm_native"


@pytest.mark.parametrize(
    "module, line, contract",
    [
        ("base/errors.py", "import adaptarm.sim.loop", "layers"),  # upward
        ("model/payload.py", "from adaptarm.studies import compare", "layers"),
        ("studies/report.py", "import adaptarm.tools.animate", "layers"),  # siblings are independent
        ("tools/animate.py", "import adaptarm.cli", "nothing imports cli"),
        ("control/controllers/base.py", "import adaptarm_native", NATIVE_CONTRACT),
        ("output/tables.py", "import adaptarm_native", NATIVE_CONTRACT),  # only its accessor may
    ],
)
def test_a_deliberate_violation_breaks_the_contract(tmp_path, module, line, contract):
    tree = tmp_path / "src"
    shutil.copytree(SRC, tree / "adaptarm", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tree / "adaptarm" / module
    target.write_text(target.read_text() + f"\n{line}  # deliberate violation\n")
    res = _lint(tree, tmp_path)
    assert res.returncode != 0
    broken = [ln.split(" BROKEN")[0] for ln in res.stdout.splitlines() if " BROKEN" in ln]
    assert contract in broken, res.stdout[-2000:]


def test_the_package_root_is_the_facade_and_the_layers():
    modules = {p.name for p in SRC.glob("*.py")}
    assert modules <= {"__init__.py", "__main__.py"}, modules
    folders = {p.name for p in SRC.iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert folders == layer_folders(), folders ^ layer_folders()


MAX_FUNCTION_LINES = 80


def _long_functions(limit: int) -> list[str]:
    out = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > limit:
                    out.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name} ({length} lines)")
    return out


def test_no_function_in_src_is_longer_than_80_lines():
    assert _long_functions(MAX_FUNCTION_LINES) == []


def test_the_function_counter_sees_a_long_function(tmp_path, monkeypatch):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "long.py").write_text(f"def f():\n{body}\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path)
    assert _long_functions(MAX_FUNCTION_LINES) == [f"long.py:1 f ({MAX_FUNCTION_LINES + 1} lines)"]


def test_every_public_module_declares_all():
    missing = []
    for path in sorted(SRC.rglob("*.py")):
        if path.name.startswith("_") and path.name != "__init__.py" or path.name == "__main__.py":
            continue
        tree = ast.parse(path.read_text())
        names = {
            t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)
        }
        names |= {
            n.target.id for n in tree.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)
        }
        if "__all__" not in names:
            missing.append(str(path.relative_to(SRC)))
    assert missing == []


def test_the_facade_names_resolve_lazily():
    code = (
        "import sys, adaptarm; assert 'pinocchio' not in sys.modules and 'scipy' not in sys.modules;"
        "[getattr(adaptarm, n) for n in adaptarm.__all__]; print('ok')"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


def test_old_deep_imports_still_work_and_warn():
    import adaptarm
    from adaptarm.sim import loop

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from adaptarm.robots.dh import DHLink
        from adaptarm.simulation import simulate  # noqa: F401  (the 0.1 path)
    assert simulate is loop.simulate
    from adaptarm.model.robots.dh import DHLink as new

    assert DHLink is new
    msgs = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
    assert any("adaptarm.simulation moved to adaptarm.sim.loop" in m for m in msgs), msgs
    assert adaptarm.robots.get  # the facade's attribute survives
