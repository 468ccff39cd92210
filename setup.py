"""Copies the pipeline files and the paper's Table 1 into the wheel (``ncframe/_shipped/``).

Everything else is in pyproject.toml. The files stay at the top of the checkout, where the design puts them;
without this step a non-editable install (``pip install .``, a wheel) would have no ``table1`` pipeline.
"""

import runpy
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
SHIPPED = runpy.run_path(str(HERE / "ncframe" / "shipped.py"))["SHIPPED"]  # one list, kept where it is used


class BuildPyWithShippedFiles(build_py):
    def run(self):
        super().run()
        target = Path(self.build_lib) / "ncframe" / "_shipped"
        shutil.rmtree(target, ignore_errors=True)  # an in-tree build reuses build/lib: no file deleted since may stay
        for pattern in SHIPPED:
            files = sorted(HERE.glob(pattern))
            if not files:
                raise RuntimeError(f"setup.py: nothing matches {pattern!r} in {HERE}; the wheel would lack it")
            for source in files:
                destination = target / source.relative_to(HERE)
                destination.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(source, destination)


setup(cmdclass={"build_py": BuildPyWithShippedFiles})
