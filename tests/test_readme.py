"""CI runs exactly the README's test command, so the front door cannot drift from what is tested."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def block_after(heading: str) -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    match = re.search(rf"^## {re.escape(heading)}\n.*?```(?:bash|sh)\n(.*?)```", text, re.S | re.M)
    assert match, f"README has no fenced command under '## {heading}'"
    return match.group(1).strip()


def test_ci_runs_the_readme_test_command_as_written():
    command = block_after("Run the tests")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert command in ci.splitlines(), "the README's test command must appear verbatim as a line of .ci/run"


def test_readme_install_command_runs_the_main_job_and_installs_every_plugin():
    command = block_after("Install and run")
    assert "ncframe pipeline table1" in command
    for plugin in sorted(p.name for p in (ROOT / "plugins").iterdir() if (p / "pyproject.toml").exists()):
        assert f"plugins/{plugin}" in command
        assert f"plugins/{plugin}" in block_after("Run the tests")
