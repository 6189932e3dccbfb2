"""docs/effects.md is the page generated from the physics registry, complete."""

from __future__ import annotations

from pathlib import Path

from isph.apps.effects_page import effects_page
from isph.flow.physics import PHYSICS

PAGE = Path(__file__).resolve().parents[1] / "docs" / "effects.md"


def test_the_effects_page_is_the_registry():
    """Regenerate with: python -m isph.apps.effects_page > docs/effects.md"""
    assert PAGE.read_text() == effects_page()


def test_the_page_names_every_effect_and_parameter():
    text = effects_page()
    for name in PHYSICS.names():
        assert f"`{name}`" in text
        for key in PHYSICS.get(name).PARAMS:
            assert f"| `{key}` |" in text
    assert "| `nu` | required | m^2/s |" in text
