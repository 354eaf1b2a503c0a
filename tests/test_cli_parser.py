"""The parser is built for the command given only: the same options and help as the full parser,
and none of the other commands' modules imported (what keeps a command's start-up its own)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from latpanel.cli import COMMANDS, build_parser


def _command_parser(parser, name):
    groups = next(a for a in parser._actions if a.dest == "group")
    return groups.choices[name]


@pytest.mark.parametrize("name", [c[0] for c in COMMANDS])
def test_a_command_parser_built_alone_is_the_full_parsers(name):
    alone = _command_parser(build_parser([name]), name)
    full = _command_parser(build_parser(), name)
    assert alone.format_help() == full.format_help()
    assert alone._defaults == full._defaults
    subcommands = [a for a in full._actions if a.dest == "command"]
    assert subcommands or full.get_default("handler") is not None
    for sub in subcommands:
        alone_sub = next(a for a in alone._actions if a.dest == "command")
        for word, parser in sub.choices.items():
            assert alone_sub.choices[word].format_help() == parser.format_help()
            assert alone_sub.choices[word]._defaults == parser._defaults


def test_the_top_level_help_names_every_command_without_building_them():
    top = build_parser([]).format_help()
    assert top == build_parser().format_help()
    for name, _, _, help_line in COMMANDS:
        assert f"{name}" in top and help_line in top


@pytest.mark.parametrize("argv, own", [(["stream", "x.png"], "stream"), (["--help"], None),
                                       (["layout", "check", "a.json"], "layout")])
def test_parsing_one_command_imports_no_other_command_and_no_numpy(argv, own):
    code = ("import sys\nfrom latpanel.cli import build_parser\n"
            f"build_parser({argv!r})\n"
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('latpanel.cli.') or m in ('numpy', 'cv2'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    commands = {f"latpanel.cli.{module}" for _, module, _, _ in COMMANDS}
    assert sorted(m for m in out if m in commands) == ([f"latpanel.cli.{own}"] if own else [])
    assert "numpy" not in out and "cv2" not in out
