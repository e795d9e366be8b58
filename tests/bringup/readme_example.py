"""The user test of the README's "Testing your code against the graph", as it is printed."""

from __future__ import annotations

from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"
MARKER = "<!-- readme-example:"


def readme_example(text: str | None = None) -> str:
    """The first ```python block after the README's readme-example marker, verbatim."""
    body = README.read_text(encoding="utf-8") if text is None else text
    after = body[body.index(MARKER) :]
    start = after.index("```python\n") + len("```python\n")
    return after[start : after.index("\n```", start) + 1]
