"""docs/effects.md, generated from the physics registry: every effect a scene can name,
its aliases, what it does (its docstring's first paragraph) and its parameters with
their defaults, units and meaning.

    python -m isph.apps.effects_page > docs/effects.md

``tests/test_effects_page.py`` checks that the page in docs/ is this text, so a term
or a parameter cannot be added without the page.
"""

from __future__ import annotations

import inspect

from ..flow.physics import PHYSICS

__all__ = ["effects_page"]

HEADER = """# Effects: what a scene can name

A scene's `effects` maps these names to their parameters
(`effects={"viscosity": {"nu": 1e-3}}`); an effect the scene does not name is never
built.  Generated from the registry (`python -m isph.apps.effects_page`); units are
SI in the scene's units ("dx": in particle spacings).
"""


def _cell(value: object) -> str:
    text = "required" if value is None else f"`{value!r}`"
    return text.replace("|", "\\|")


def effects_page() -> str:
    """The page's Markdown text."""
    names: dict[type, list[str]] = {}
    for name in PHYSICS.names():
        names.setdefault(PHYSICS.get(name), []).append(name)
    out = [HEADER]
    for cls, aliases in names.items():
        doc = inspect.cleandoc(cls.__doc__ or "").split("\n\n")[0].replace("\n", " ")
        also = f" (also `{'`, `'.join(aliases[1:])}`)" if aliases[1:] else ""
        title = f"## `{aliases[0]}`{also}"
        out += [title, "", doc, ""]
        if cls.PARAMS:
            out += ["| parameter | default | units | meaning |", "| --- | --- | --- | --- |"]
            for key, p in cls.PARAMS.items():
                meaning, units = (t.replace("|", "\\|") for t in (p.meaning, p.units))
                out.append(f"| `{key}` | {_cell(p.default)} | {units} | {meaning} |")
        else:
            out.append("No parameters.")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(effects_page(), end="")
