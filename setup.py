"""Packaging hook: ship the top-level ``scenarios/`` and ``sweeps/`` folders inside the wheel.

They stay at the top of the repository (users copy them, the docs name them) and are copied
to ``adaptarm/output/data/`` at build time, where :mod:`adaptarm.output.paths` finds them through
``importlib.resources`` when adaptarm is installed from a wheel outside the checkout.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = ("scenarios", "sweeps")
PATTERNS = ("*.toml", "*.urdf")


class BuildPyWithData(build_py):
    def run(self):
        super().run()
        for folder in SHIPPED:
            src = ROOT / folder
            dst = Path(self.build_lib) / "adaptarm" / "output" / "data" / folder
            if dst.exists():
                shutil.rmtree(dst)
            for pattern in PATTERNS:
                for f in src.rglob(pattern):
                    target = dst / f.relative_to(src)
                    target.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(f, target)


setup(cmdclass={"build_py": BuildPyWithData})
