"""Finding viser's inputs in a real browser page by their labels (for the browser tests)."""

from __future__ import annotations

from typing import Any

FIELD_JS = """(label) => {
  const l = [...document.querySelectorAll('label')].find(e => e.textContent.includes(label));
  if (!l) return null;
  let el = document.getElementById(l.htmlFor);
  if (!el || el.tagName !== 'INPUT') {
    // a text input has no id; a slider's box sits beside it: the row's visible input
    const row = l.parentElement.parentElement.parentElement;
    el = row.querySelector('input:not([type=hidden])');
  }
  if (!el) return null;
  el.setAttribute('data-field', label);
  return {id: l.htmlFor, value: el.value, disabled: el.disabled};
}"""
"""The box of a viser input by its label (for a slider: the number box beside it)."""


def field(page: Any, label: str) -> dict[str, Any]:
    """``{id, value, disabled}`` of the input labelled ``label`` (one round trip)."""
    found = page.evaluate(FIELD_JS, label)
    assert found is not None, f"no input labelled {label!r}"
    return dict(found)


def number_box(page: Any, label: str) -> Any:
    """A locator of the box of the text, number or slider input labelled ``label``."""
    field(page, label)
    return page.locator(f'input[data-field="{label}"]').first


def choose(page: Any, label: str, option_text: str) -> None:
    """Pick the option containing ``option_text`` of the dropdown labelled ``label``."""
    box = number_box(page, label)
    box.click(force=True)
    page.get_by_role("option").filter(has_text=option_text).first.click()
