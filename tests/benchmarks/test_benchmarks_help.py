"""`python -m benchmarks COMMAND --help` shows each option's default once, from argparse."""

import argparse
import importlib

import pytest

from benchmarks.__main__ import COMMANDS, DefaultsHelpFormatter


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_default_is_shown_once_and_written_by_no_help_text(name):
    pytest.importorskip("torch")
    parser = argparse.ArgumentParser(prog=f"python -m benchmarks {name}", formatter_class=DefaultsHelpFormatter)
    importlib.import_module(COMMANDS[name][0]).add_arguments(parser)
    text = " ".join(parser.format_help().split())
    formatter = DefaultsHelpFormatter(parser.prog)
    for action in parser._actions:
        if action.help in (None, argparse.SUPPRESS) or not action.option_strings:
            continue
        option = f"{name} {action.option_strings[0]}"
        assert "default" not in action.help, f"{option}: {action.help!r}"
        shown = formatter._get_help_string(action).count("%(default)")
        default = action.default
        assert shown == (not (default is None or default is False or default == [] or default == argparse.SUPPRESS)), option
        if shown:
            assert f"(default: {action.default})" in text, option
