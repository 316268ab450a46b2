"""Client text in the live view's markdown is shown as typed, never as HTML or markup."""

from __future__ import annotations

from server.view.markup import Md, md_escape, md_text


def test_html_and_markdown_are_escaped() -> None:
    out = md_escape('<iframe srcdoc="<script>x()</script>"> [a](javascript:1) *b* `c`')
    assert "<" not in out and ">" not in out and '"' not in out
    assert "\\[a\\]\\(javascript:1\\)" in out and "\\*b\\*" in out and "\\`c\\`" in out
    assert "\n" not in md_escape("two\nlines")


def test_server_markdown_is_kept() -> None:
    assert md_text(Md("started run `abc`")) == "started run `abc`"
    assert md_text("started run `abc`") == "started run \\`abc\\`"
