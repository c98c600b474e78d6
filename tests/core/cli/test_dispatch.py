# SPDX-License-Identifier: GPL-3.0-or-later
"""The dispatcher: every command module is there and listed; a missing one is an error."""
import pytest

from machinedancing.core.cli import dispatch


def _commands(parser) -> set:
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    return set(sub.choices)


def test_every_command_module_contributes_its_commands():
    names = _commands(dispatch.build_parser())
    assert {"vmd", "bake", "convert", "beats", "evaluate-beats", "train", "generate", "info", "evaluate"} <= names


def test_a_missing_command_module_is_an_error_not_a_silent_gap(monkeypatch):
    monkeypatch.setattr(dispatch, "COMMAND_MODULES", dispatch.COMMAND_MODULES + ("not_a_module",))
    with pytest.raises(ModuleNotFoundError, match="not_a_module"):
        dispatch.build_parser()
