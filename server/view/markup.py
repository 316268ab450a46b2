"""Text for the live view's markdown: everything not written by the server is escaped.

viser renders markdown with raw HTML enabled, so a note that repeated what a client typed
(``<iframe srcdoc=…>``) would run script in every browser showing the view. Every string
that can hold client input goes through `md_escape` before it reaches a markdown element;
text the server composes itself (with markdown on purpose) is marked `Md`.
"""

from __future__ import annotations

import html

__all__ = ["Md", "md_escape", "md_text"]

_MD_PUNCTUATION = "\\`*_{}[]()#+-.!|~"


class Md(str):
    """Markdown the server wrote itself (any client text inside it already escaped)."""

    __slots__ = ()


def md_escape(text: object) -> str:
    """``text`` as literal characters in markdown: no HTML, no links, no emphasis.

    HTML's special characters become entities (``<`` → ``&lt;``) and markdown's
    punctuation is backslash-escaped, so the text shows exactly as typed. Line breaks are
    kept as spaces (a note is one paragraph).
    """
    s = str(text).replace("\r", " ").replace("\n", " ")
    s = "".join(f"\\{c}" if c in _MD_PUNCTUATION else c for c in s)
    return html.escape(s, quote=True)


def md_text(text: str) -> str:
    """Markdown for ``text``: `Md` as it is, anything else escaped (see `md_escape`)."""
    return str(text) if isinstance(text, Md) else md_escape(text)
