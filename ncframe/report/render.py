"""A tiny document model rendered to Markdown and to self-contained HTML (figures as data URIs).

The report is built once as blocks, so the two formats cannot drift apart, and the HTML
needs no Markdown library: it opens anywhere, mailed or copied, without its figures folder.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Heading:
    level: int
    text: str


@dataclass
class Para:
    text: str


@dataclass
class Bullets:
    items: list[str]


@dataclass
class Table:
    headers: list[str]
    rows: list[list[str]]
    align: str | None = None  # one of "l"/"r" per column; default: first left, rest right


@dataclass
class Image:
    path: Path  # absolute
    alt: str
    caption: str = ""


@dataclass
class Code:
    text: str


Block = Heading | Para | Bullets | Table | Image | Code


@dataclass
class Document:
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)


# ------------------------------------------------------------------ Markdown
def to_markdown(doc: Document, base: Path) -> str:
    out = [f"# {doc.title}", ""]
    for b in doc.blocks:
        if isinstance(b, Heading):
            out += [f"{'#' * (b.level + 1)} {b.text}", ""]
        elif isinstance(b, Para):
            out += [b.text, ""]
        elif isinstance(b, Bullets):
            out += [f"- {item}" for item in b.items] + [""]
        elif isinstance(b, Table):
            align = b.align or "l" + "r" * (len(b.headers) - 1)
            out.append("| " + " | ".join(_cell(h) for h in b.headers) + " |")
            out.append("| " + " | ".join("---:" if a == "r" else "---" for a in align) + " |")
            out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in b.rows]
            out.append("")
        elif isinstance(b, Image):
            rel = _relative(b.path, base)
            out += [f"![{b.alt}]({rel})", ""]
            if b.caption:
                out += [f"*{b.caption}*", ""]
        elif isinstance(b, Code):
            out += ["```", b.text.rstrip("\n"), "```", ""]
    return "\n".join(out).rstrip() + "\n"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _relative(path: Path, base: Path) -> str:
    try:
        return path.resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        return path.as_posix()


# ---------------------------------------------------------------------- HTML
STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:72rem;margin:2rem auto;padding:0 1rem;
line-height:1.45;color:#222}
table{border-collapse:collapse;margin:0.5rem 0 1rem;font-size:0.9rem}
th,td{border:1px solid #ccc;padding:0.25rem 0.5rem}th{background:#f3f3f3}td.r,th.r{text-align:right}
img{max-width:100%;border:1px solid #eee}figcaption{font-style:italic;color:#555;margin-bottom:1rem}
code,pre{background:#f6f6f6;font-family:ui-monospace,Menlo,Consolas,monospace}pre{padding:0.5rem;overflow:auto}
"""


def to_html(doc: Document) -> str:
    """Self-contained HTML: every figure is embedded as a base64 ``data:`` URI."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(doc.title)}</title><style>{STYLE}</style></head><body>",
             f"<h1>{_inline(doc.title)}</h1>"]
    for b in doc.blocks:
        if isinstance(b, Heading):
            n = min(b.level + 1, 6)
            parts.append(f"<h{n}>{_inline(b.text)}</h{n}>")
        elif isinstance(b, Para):
            parts.append(f"<p>{_inline(b.text)}</p>")
        elif isinstance(b, Bullets):
            parts.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            align = b.align or "l" + "r" * (len(b.headers) - 1)
            head = "".join(f'<th class="{a}">{_inline(h)}</th>' for h, a in zip(b.headers, align))
            body = "".join(
                "<tr>" + "".join(f'<td class="{a}">{_inline(c)}</td>' for c, a in zip(row, align)) + "</tr>"
                for row in b.rows
            )
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif isinstance(b, Image):
            data = base64.b64encode(b.path.read_bytes()).decode("ascii")
            parts.append(f'<figure><img alt="{html.escape(b.alt)}" src="data:image/png;base64,{data}">'
                         + (f"<figcaption>{_inline(b.caption)}</figcaption>" if b.caption else "") + "</figure>")
        elif isinstance(b, Code):
            parts.append(f"<pre><code>{html.escape(b.text)}</code></pre>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*([^*]+)\*\*")
_ITALIC = re.compile(r"(?<![*\w])\*([^*]+)\*(?![*\w])")


def _inline(text: str) -> str:
    """The little inline Markdown the report uses: `code`, **bold**, *italic*."""
    pieces = _CODE.split(str(text))
    out = []
    for i, piece in enumerate(pieces):
        if i % 2:
            out.append(f"<code>{html.escape(piece)}</code>")
        else:
            escaped = html.escape(piece)
            escaped = _BOLD.sub(r"<strong>\1</strong>", escaped)
            escaped = _ITALIC.sub(r"<em>\1</em>", escaped)
            out.append(escaped)
    return "".join(out)
