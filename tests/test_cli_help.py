"""`--help` keeps its promises: every option says what it is for, and shows its default as one would type it."""

import argparse

import pytest

from fusionnav.cli import build_parser, readable_default


def commands(parser: argparse.ArgumentParser, name: str = "fusionnav"):
    """(command name, its parser) for every command and subcommand."""
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from commands(sub, f"{name} {sub_name}")


COMMANDS = dict(commands(build_parser()))


@pytest.mark.parametrize(
    "command",
    list(COMMANDS),
)
def test_every_option_has_a_help_line(command):
    missing = [
        action.option_strings[0] if action.option_strings else action.dest
        for action in COMMANDS[command]._actions
        if not isinstance(action, (argparse._HelpAction, argparse._SubParsersAction))
        and not (action.help or "").strip()
    ]
    assert not missing, f"'{command}' options without help: {', '.join(missing)}"


def test_there_are_many_commands_to_walk():
    assert len(COMMANDS) > 20


def _help_of(command: str, flag: str) -> str:
    """The help text of one option, on one line."""
    return " ".join(COMMANDS[command].format_help().split("\n  " + flag, 1)[1].split("\n  -", 1)[0].split())


def test_a_default_of_0_shows():
    assert "(default: 0)" in _help_of("fusionnav sim record", "--seed-start")


def test_a_tuple_default_shows_as_typed():
    assert "(default: 90 160)" in _help_of("fusionnav train", "--input-hw")


def test_readable_default_writes_sequences_as_typed_and_dicts_as_json():
    assert readable_default((45, 80)) == "45 80"
    assert readable_default(["netemb", "netgated"]) == "netemb netgated"
    assert readable_default({"embed_dim": 128}) == '{"embed_dim": 128}'
    assert readable_default(0.0) == "0.0"


def test_flags_and_options_without_a_value_show_no_default():
    help_text = _help_of("fusionnav evaluate", "--no-progress")
    assert "default" not in help_text
    assert "default: None" not in COMMANDS["fusionnav export"].format_help()


@pytest.mark.parametrize(
    "command, flag, choices",
    [
        ("fusionnav sim record", "--family", ("known", "unknown")),
        ("fusionnav navigate", "--family", ("known", "unknown")),
        ("fusionnav navigate", "--modality", ("fused", "color", "depth")),
        ("fusionnav evaluate", "--modality", ("fused", "color", "depth")),
        ("fusionnav saliency", "--modality", ("fused", "color", "depth")),
        ("fusionnav drive", "--modality", ("fused", "color", "depth")),
        ("fusionnav train", "--model", ("netemb", "netconemb", "netgated")),
    ],
)
def test_enumerations_take_choices(command, flag, choices):
    (action,) = [a for a in COMMANDS[command]._actions if flag in a.option_strings]
    assert tuple(action.choices) == choices
