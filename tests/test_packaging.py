"""A wheel, not only an editable install, carries the pipeline files and the paper's Table 1.

They live at the top of the checkout (pipelines/, data/), outside the package; without setup.py's copy step
`pip install .` gave a `ncframe pipeline table1` that knew no pipelines and a report without the paper's column.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from ncframe.fingerprint import NCFRAME_SOURCE
from ncframe.shipped import CHECKOUT, SHIPPED

SOURCE_FILES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md")


def _build_wheel(tmp_path: Path) -> Path:
    """Build ncframe's wheel from a copy of the checkout (so no build/ folder lands in it)."""
    tree = tmp_path / "tree"
    shutil.copytree(CHECKOUT / "ncframe", tree / "ncframe",
                    ignore=shutil.ignore_patterns("__pycache__", "_shipped", "*.nbi", "*.nbc"))
    for name in SOURCE_FILES:
        shutil.copy2(CHECKOUT / name, tree / name)
    for pattern in SHIPPED:
        for path in CHECKOUT.glob(pattern):
            (tree / path.relative_to(CHECKOUT)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, tree / path.relative_to(CHECKOUT))
    out = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(tree)],
                   check=True, capture_output=True, text=True)
    (wheel,) = out.glob("ncframe-*.whl")
    return wheel


def test_wheel_ships_pipelines_and_paper_table_and_uses_them(tmp_path):
    wheel = _build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        for pattern in SHIPPED:
            expected = sorted(CHECKOUT.glob(pattern))
            assert expected, pattern
            for path in expected:
                inside = f"ncframe/_shipped/{path.relative_to(CHECKOUT).as_posix()}"
                assert inside in names, inside
                assert archive.read(inside) == path.read_bytes(), inside
        assert "ncframe/topologies/start.json" in names
        installed = tmp_path / "installed"
        archive.extractall(installed)

    # The unpacked wheel, imported first, finds its own copies (not the checkout's) and runs with them.
    probe = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "from pathlib import Path\n"
        "import ncframe\n"
        "assert Path(ncframe.__file__).is_relative_to(sys.argv[1]), ncframe.__file__\n"
        "from ncframe.pipeline import list_pipelines, load_pipeline\n"
        "from ncframe.report.paper import paper_table1\n"
        "print(sorted(name for name, *_ in list_pipelines()))\n"
        "config = load_pipeline('table1', preset='smoke')\n"
        "print(Path(config.source).is_relative_to(sys.argv[1]), len(paper_table1()))\n"
        "from ncframe.fingerprint import NCFRAME_SOURCE; print(NCFRAME_SOURCE)\n"
    )
    done = subprocess.run([sys.executable, "-c", probe, str(installed)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == str(sorted(p.stem for p in (CHECKOUT / "pipelines").glob("*.toml")))
    assert lines[1] == "True 9"  # Table 1's nine rows
    assert lines[2] == NCFRAME_SOURCE  # a wheel and the checkout it was built from name the same code
