"""Help texts and docs point only to files inside the repository."""

import argparse
import re
from pathlib import Path

from fusionnav.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def every_help_text(parser: argparse.ArgumentParser) -> list[str]:
    texts = [parser.format_help()]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                texts += every_help_text(sub)
    return texts


def test_no_help_text_sends_users_outside_the_repository():
    texts = every_help_text(build_parser())
    assert len(texts) > 20
    joined = "\n".join(texts)
    assert "DESIGN.md" not in joined
    for path in set(re.findall(r"\b((?:docs|firmware|scripts|benchmarks)/[\w./-]+\.\w+)", joined)):
        assert (ROOT / path).is_file(), f"help text names {path}, which is not in the repository"


def test_the_docs_and_readme_name_only_files_that_exist():
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = doc.read_text()
        assert "DESIGN.md" not in text, doc
        for path in set(re.findall(r"`((?:docs|src/fusionnav|firmware|tests)/[\w./-]+\.\w+)`", text)):
            assert (ROOT / path).exists(), f"{doc.name} names {path}, which is not in the repository"
