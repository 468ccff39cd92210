"""The plugin-author guide's example works as written.

Extracts every ```` ```LANG file=PATH ```` block of docs/plugin-guide.md into a temporary folder,
pip-installs the example distribution into a fresh virtual environment, and there runs what the
guide tells the reader to run: ``ncframe plugins --json``, the example's own conformance tests,
``ncframe run --strategy sprout`` and the guide's pipeline file.

The fresh venv stands in for "pip install ncframe": it sees the test runner's site-packages
(ncframe and its dependencies, already installed) through a ``.pth`` file, so nothing but the
example's build backend is fetched. (``python -m venv --system-site-packages`` from a venv's
python would expose the *base* interpreter's packages, not the venv's.) The runner's bundled
plugins (``plugins/growth_*``) are hidden from it: the fresh venv gets those the guide's install
step names, and only those, so a guide that forgets one fails here as it would for its reader.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "plugin-guide.md"
BLOCK = re.compile(r"^```(\w+) file=(\S+)\n(.*?)^```$", re.S | re.M)
NCFRAME = "import sys; from ncframe.cli import main; sys.argv[0] = 'ncframe'; main()"


REPO = GUIDE.parents[1]
BUNDLED = re.compile(r"ncframe[_-]growth[_-](random|complexity|neat)", re.I)  # their dist-info and editable hooks


def guide_bundled_plugins() -> list[str]:
    """The ``-e path/to/ncframe/plugins/...`` arguments of the guide's install step, pointing at this checkout."""
    line = re.search(r"^pip install -e path/to/ncframe .*$", GUIDE.read_text(encoding="utf-8"), re.M)
    assert line, "the guide's install step (pip install -e path/to/ncframe ...)"
    paths = re.findall(r"-e path/to/ncframe/(plugins/\S+)", line.group(0))
    return [arg for path in paths for arg in ("-e", str(REPO / path))]


def guide_files() -> dict[str, str]:
    return {path: body for _lang, path, body in BLOCK.findall(GUIDE.read_text(encoding="utf-8"))}


def test_guide_names_every_hook_and_the_example_files():
    text = GUIDE.read_text(encoding="utf-8")
    for hook in ("register_growth_strategies", "register_simulators", "register_trainers", "register_executors"):
        assert hook in text
    files = guide_files()
    assert {"ncframe-growth-sprout/pyproject.toml", "ncframe-growth-sprout/ncframe_growth_sprout.py",
            "ncframe-growth-sprout/tests/test_sprout.py", "ncframe-growth-sprout/sprout-xor.toml",
            "ncframe-task-lead/pyproject.toml", "ncframe-task-lead/ncframe_task_lead.py",
            "ncframe-task-lead/tests/test_lead.py", "ncframe-trainer-hill/pyproject.toml",
            "ncframe-trainer-hill/ncframe_trainer_hill.py", "ncframe-trainer-hill/tests/test_hill.py"} <= set(files)


@pytest.fixture(scope="module")
def sprout_env(tmp_path_factory):
    """The guide's example written out and installed in a fresh venv: (folder, venv python, env)."""
    root = tmp_path_factory.mktemp("guide")
    for rel, body in guide_files().items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(body, encoding="utf-8")
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(subprocess.check_output([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                        text=True).strip())
    runner = root / "runner-site"  # the runner's site-packages without its bundled plugins
    runner.mkdir()
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if not BUNDLED.search(entry.name):
            (runner / entry.name).symlink_to(entry)
    (site / "_ncframe_runner_site.pth").write_text(f"import site; site.addsitedir({str(runner)!r})\n",
                                                   encoding="utf-8")
    env = {**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1", "PYTHONNOUSERSITE": "1"}
    env.pop("PYTHONPATH", None)
    install = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", *guide_bundled_plugins(),
         "-e", str(root / "ncframe-growth-sprout"), "-e", str(root / "ncframe-task-lead"),
         "-e", str(root / "ncframe-trainer-hill")],
        capture_output=True, text=True, env=env,
    )
    assert install.returncode == 0, install.stdout + install.stderr
    return root, python, env


def ncframe(sprout_env, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    root, python, env = sprout_env
    done = subprocess.run([str(python), "-c", NCFRAME, *args], capture_output=True, text=True, env=env,
                          cwd=cwd or root)
    assert done.returncode == 0, done.stdout + done.stderr
    return done


def test_installed_example_is_listed_by_ncframe_plugins(sprout_env):
    listing = json.loads(ncframe(sprout_env, "plugins", "--json").stdout)
    rows = {(p["kind"], p["name"]): p for p in listing["plugins"]}
    sprout = rows[("growth_strategy", "sprout")]
    assert sprout["distribution"] == "ncframe-growth-sprout" and sprout["version"] == "0.1.0"
    assert sprout["description"].startswith("split a fixed number")
    assert not listing["broken"], listing["broken"]
    _root, python, _env = sprout_env
    location = subprocess.check_output([str(python), "-c", "import ncframe_growth_sprout as m; print(m.__file__)"],
                                       text=True)
    assert "ncframe-growth-sprout" in location  # the editable install, not something else on the path


def test_example_conformance_tests_pass(sprout_env):
    root, python, env = sprout_env
    done = subprocess.run([str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                          cwd=root / "ncframe-growth-sprout", capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "3 passed" in done.stdout


def test_example_runs_with_ncframe_run_and_grows(sprout_env):
    root, python, env = sprout_env
    subprocess.run([str(python), "-c", "import ncframe; ncframe.layered_network(3, [], 1).save('xor-start.json')"],
                   cwd=root, check=True, env=env)
    out = root / "runs" / "sprout-xor"
    summary = json.loads(ncframe(sprout_env, "run", "--task", "xor", "--topology", "xor-start.json", "--strategy",
                                 "sprout", "--steps", "2", "--generations", "2", "--population", "4", "--out",
                                 str(out), "--json", "--quiet").stdout)
    assert summary["strategy"] == "sprout" and summary["strategy_settings"] == {"splits": 1}
    hidden = [stage["hidden"] for stage in summary["stages"]]
    assert hidden == [0, 1, 2]
    grown = json.loads((out / "networks" / "stage-02.json").read_text())
    assert sum(n["kind"] == "hidden" for n in grown["neurons"]) == 2


def test_example_runs_in_the_guides_pipeline_file(sprout_env):
    root, python, env = sprout_env
    # as the guide says: from the folder holding ncframe-growth-sprout/, with step 4's xor-start.json there
    subprocess.run([str(python), "-c", "import ncframe; ncframe.layered_network(3, [], 1).save('xor-start.json')"],
                   cwd=root, check=True, env=env)
    out = root / "runs" / "pipeline"
    done = ncframe(sprout_env, "pipeline", "ncframe-growth-sprout/sprout-xor.toml", "--out", "runs/pipeline",
                   "--workers", "1", "--no-report", "--json", cwd=root)
    summary = _first_json(done.stdout)
    assert summary["stages_run"] == 2 * (1 + 3 + 3)  # repeats x (start + sprout 0..2 + random 0..2)
    manifest = json.loads((out / "manifest.json").read_text())
    assert "ncframe-growth-sprout" in json.dumps(manifest)


def _first_json(text: str) -> dict:
    return json.JSONDecoder().raw_decode(text.lstrip())[0]


def _listed_tested_and_its_command(sprout_env, key: tuple[str, str], distribution: str, run_args: str) -> list[str]:
    """An example plugin of the guide is listed by `ncframe plugins`, its own tests pass, and the guide's
    `python -c ...` line before its `ncframe run RUN_ARGS` command has run: returns that command's arguments."""
    root, python, env = sprout_env
    listing = json.loads(ncframe(sprout_env, "plugins", "--json").stdout)
    entry = {(p["kind"], p["name"]): p for p in listing["plugins"]}[key]
    assert entry["distribution"] == distribution and not listing["broken"]
    done = subprocess.run([str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                          cwd=root / distribution, capture_output=True, text=True, env=env)
    assert done.returncode == 0 and "3 passed" in done.stdout, done.stdout + done.stderr
    command = re.search(rf"^python -c (\".*?\")\nncframe run ({run_args})$", GUIDE.read_text(encoding="utf-8"), re.M)
    assert command, f"the guide's commands for the {key[0]} example"
    subprocess.run([str(python), "-c", command.group(1).strip('"')], cwd=root, check=True, env=env)
    return command.group(2).split()


def test_the_guides_task_conforms_and_trains_with_a_bundled_strategy(sprout_env):
    """The simulator example: listed, its own conformance tests pass, and `ncframe run` grows a network on it."""
    args = _listed_tested_and_its_command(sprout_env, ("simulator", "lead"), "ncframe-task-lead",
                                          r"--task lead .*") + ["--population", "4", "--generations", "2", "--out", "runs/lead",
                                       "--json", "--quiet"]  # the guide's command, at a tiny budget
    summary = json.loads(ncframe(sprout_env, "run", *args).stdout)
    assert summary["task"] == "lead" and summary["simulator_settings"] == {"steps": 16, "lead": 0.5}
    assert [stage["hidden"] for stage in summary["stages"]][0] == 3 and len(summary["stages"]) == 3


def test_the_guides_trainer_conforms_and_trains_alone_and_in_a_lineage(sprout_env):
    """The trainer example: listed, its own tests pass, the guide's command trains with it, and a growth lineage
    retrains every step with it."""
    args = _listed_tested_and_its_command(sprout_env, ("trainer", "hill"), "ncframe-trainer-hill",
                                          r"--task xor .*--trainer hill.*")
    summary = json.loads(ncframe(sprout_env, "run", *args, "--out", "runs/hill", "--json", "--quiet").stdout)
    assert summary["trainer"] == "hill" and summary["trainer_settings"]["sigma"] == 0.5
    assert summary["evaluations"] == 31 * 9 + 5  # 31 generations of 1 + 8, then 5 final episodes
    lineage = json.loads(ncframe(sprout_env, "run", "--task", "xor", "--topology", "xor-2.json", "--trainer", "hill",
                                 "--strategy", "sprout", "--steps", "1", "--generations", "2", "--out",
                                 "runs/hill-sprout", "--json", "--quiet").stdout)
    assert [stage["hidden"] for stage in lineage["stages"]] == [2, 3]
