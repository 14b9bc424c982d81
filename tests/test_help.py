"""Every flag of every command says, in --help, what it does and what happens without it."""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator
from pathlib import Path

from daor.cli import _DefaultsFormatter, build_parser


def commands(parser: argparse.ArgumentParser, name: str = "daor"
             ) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """Every parser under `parser`, with its command line ("daor data sim")."""
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, child in action.choices.items():
                yield from commands(child, f"{name} {sub}")


def shortfalls() -> list[str]:
    """'COMMAND FLAG: why' for each flag without help, or taking a value, not required, whose
    help names no default."""
    out = []
    for name, parser in commands(build_parser()):
        formatter = _DefaultsFormatter(name)
        for action in parser._actions:
            if (not action.option_strings or action.help == argparse.SUPPRESS
                    or isinstance(action, (argparse._HelpAction, argparse._VersionAction))):
                continue  # a positional, --help, --version, or an old spelling kept hidden
            flag = "/".join(action.option_strings)
            if not action.help:
                out.append(f"{name} {flag}: no help")
            elif (action.nargs != 0 and not action.required
                  and "default" not in formatter._get_help_string(action)):
                out.append(f"{name} {flag}: takes a value and names no default")
    return out


def test_every_flag_has_help_and_every_value_a_default() -> None:
    assert shortfalls() == []


def test_the_walk_finds_flags_that_fall_short(monkeypatch) -> None:
    real = build_parser

    def with_bad_flags() -> argparse.ArgumentParser:
        parser = real()
        parser.add_argument("--bare", type=int)
        parser.add_argument("--vague", type=int, help="how many")
        parser.add_argument("--zero", type=int, default=0, help="how many")  # shown: "default 0"
        return parser

    monkeypatch.setattr(__import__(__name__), "build_parser", with_bad_flags)
    assert shortfalls() == ["daor --bare: no help", "daor --vague: takes a value and names no "
                            "default"]


def test_a_deprecated_spelling_still_works_and_says_the_new(capsys) -> None:
    parser = build_parser()
    args = parser.parse_args(["data", "sim", "out.h5", "--quiet"])
    assert args.no_progress is True
    assert capsys.readouterr().err == "daor: --quiet is deprecated, use --no-progress\n"
    assert parser.parse_args(["data", "sim", "out.h5"]).no_progress is False


#: A move of the gripper is an *action*; these would be a second word for it where a
#: determiner or a count makes them nouns ("a turn", "5 moves", "random rotations").
SECOND_WORDS = re.compile(
    r"\b(?:an?|the|one|each|every|its|which|random|learned|first|next|more|per|"
    r"after|\d+(?:-\d+)?) (?:turns?|moves?|rotations?)\b(?! track| range| of the joint)",
    re.IGNORECASE)


def help_texts() -> Iterator[tuple[str, str]]:
    for name, parser in commands(build_parser()):
        yield name, parser.format_help()


def test_one_word_for_an_action_in_help_readme_and_docs() -> None:
    root = Path(__file__).resolve().parents[1]
    texts = [*help_texts(), *((str(p.relative_to(root)), p.read_text())
                              for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))])]
    found = [f"{where}: {m.group(0)!r}" for where, text in texts
             for m in SECOND_WORDS.finditer(" ".join(text.split()))]
    assert found == []
