"""Every hook is documented in docs/hooks.md and every kind has at least one registered class."""

from __future__ import annotations

import inspect
from pathlib import Path

from ncframe import hookspecs, plugins

DOCS = Path(__file__).resolve().parents[1] / "docs" / "hooks.md"


def hook_names() -> list[str]:
    return [name for name, fn in inspect.getmembers(hookspecs, inspect.isfunction) if name.startswith("register_")]


def test_every_hook_has_a_docs_section_and_a_docstring():
    text = DOCS.read_text(encoding="utf-8")
    names = hook_names()
    assert len(names) == len(plugins.KINDS)
    for name in names:
        assert f"## {name}\n" in text, f"docs/hooks.md has no section for {name}"
        assert (getattr(hookspecs, name).__doc__ or "").strip(), f"{name} has no docstring"


def test_every_hook_is_exercised_by_a_registered_class():
    reg = plugins.registry()
    for kind, (hook_name, _bases, _human) in plugins.KINDS.items():
        assert reg.entries[kind], f"no plugin registers anything through {hook_name}"
