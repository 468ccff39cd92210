"""A report written over an earlier one: what the earlier one wrote and this one does not is removed, and nothing
else. Its figures and recordings describe other data than the new report (an old ``report.html``, figures under
``--no-figures``, the recording of an arm no longer there), while a file of the user's own beside them is theirs.

Which files a report wrote is in its ``report.json`` (``written``, paths relative to the folder). A report.json
from before that list existed says nothing of figures/ and routes/, so only its top-level files are taken as its;
a combined report's own folder (``--out``, marked) holds report files only, so all of them are.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..pipeline.dataset import REPORT_FILES, REPORT_FOLDERS, report_folder_files

WRITTEN = "written"  # report.json's list of the files its report wrote
ALWAYS = ("report.md", "report.json", "table1.csv", "table1.tex", "tests.csv")  # what write_files writes
Stamps = dict[Path, tuple[int, int]]


def report_files(out: Path) -> Stamps:
    """The files in ``out`` a report may have written (by name and pattern), with inode and modification time:
    every write replaces its file, so a changed stamp tells a rewritten one."""
    files = [out / name for name in REPORT_FILES if (out / name).is_file()]
    files += [f for name in REPORT_FOLDERS for f in report_folder_files(out, name)]
    return {f: (f.stat().st_ino, f.stat().st_mtime_ns) for f in files}


class Rewrite:
    """Taken before a report is made in ``out``; :meth:`written` after its figures and recordings, before
    ``report.json``; :meth:`remove_stale` last."""

    def __init__(self, out: Path, *, report_only: bool = False):
        self.out = out
        self.before = report_files(out)
        self.earlier = self._earlier(report_only)

    def _earlier(self, report_only: bool) -> set[Path]:
        try:
            listed = json.loads((self.out / "report.json").read_text(encoding="utf-8")).get(WRITTEN)
        except (OSError, ValueError, AttributeError):
            listed = None
        if isinstance(listed, list):
            return {self.out / p for p in listed if isinstance(p, str) and ".." not in Path(p).parts}
        if report_only:
            return set(self.before)
        return {f for f in self.before if f.parent == self.out}

    def written(self, *, html: bool) -> list[str]:
        """This report's files: those written or rewritten since it began, and those still to come."""
        changed = {f for f, stamp in report_files(self.out).items() if self.before.get(f) != stamp}
        names = {str(f.relative_to(self.out)) for f in changed} | set(ALWAYS) | ({"report.html"} if html else set())
        return sorted(names)

    def remove_stale(self, written: list[str]) -> None:
        keep = {self.out / name for name in written}
        for file in sorted(self.earlier - keep):
            stamp = self.before.get(file)
            if stamp is not None and file.is_file() and (file.stat().st_ino, file.stat().st_mtime_ns) == stamp:
                file.unlink()
        for name in REPORT_FOLDERS:
            if (self.out / name).is_dir() and not any((self.out / name).iterdir()):
                (self.out / name).rmdir()
