"""The registry helper: names, errors listing them, and older names kept as aliases."""

from __future__ import annotations

import pytest

from isph.errors import UnknownNameError
from isph.registry import Registry


def test_an_alias_finds_its_target_and_is_not_listed():
    reg: Registry[int] = Registry("thing", argument="kind")
    reg.add("new", 1)
    reg.add("other", 2)
    reg.alias("old", "new")
    assert reg.get("old") == 1 and "old" in reg and reg.names() == ("new", "other")
    with pytest.raises(UnknownNameError, match="unknown kind 'gone'; valid thing names are: "
                       "new, other"):  # fmt: skip
        reg.get("gone")
    with pytest.raises(ValueError, match="already registered"):
        reg.alias("new", "other")
    with pytest.raises(UnknownNameError):
        reg.alias("older", "missing")
