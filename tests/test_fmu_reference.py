"""``docs/fmu-reference.md`` is what the built FMUs say: regenerate it with
``wmr-fmu info --markdown ALL > docs/fmu-reference.md`` when a port changes."""

from __future__ import annotations

from pathlib import Path

from wmr_fmu.commands.info import reference_markdown

PAGE = Path(__file__).resolve().parents[1] / "docs" / "fmu-reference.md"


def test_fmu_reference_page_is_current(built_fmus: dict[str, Path]) -> None:
    generated = reference_markdown(built_fmus)
    assert "| u_d | Real | input |" in generated  # the page holds the port tables
    assert PAGE.read_text(encoding="utf-8") == generated, (
        "docs/fmu-reference.md is stale: run wmr-fmu info --markdown ALL > docs/fmu-reference.md")
