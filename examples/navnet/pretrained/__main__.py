"""``python -m examples.navnet.pretrained``: what ships, and Table I as the model cards record it.

::

    python -m examples.navnet.pretrained                 # every shipped policy, its settings and results
    python -m examples.navnet.pretrained --split val     # the validation results instead of the test ones
    python -m examples.navnet.pretrained --recipe A      # the recipe steps that made A, with their wall clock

The options are the fields of :class:`ListConfig`; :func:`run` makes the text of one.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.common.config_cli import ConfigError, check_fields, option, parse_config
from examples.common.config_cli import build_parser as parser_of
from examples.navnet import pretrained
from examples.navnet.evaluation.table import format_paired, format_table

PROG = "python -m examples.navnet.pretrained"
SPLITS = ("val", "test")


@dataclass(frozen=True)
class ListConfig:
    """List the shipped NavNet policies and the results their model cards record."""

    split: str = option("test", "which recorded results to tabulate", choices=SPLITS)
    recipe: str | None = option(None, "print the recipe steps that made NAME instead", metavar="NAME")

    def __post_init__(self) -> None:
        check_fields(self, choices=(("split", SPLITS),))
        if self.recipe is not None and not isinstance(self.recipe, str):
            raise ValueError(f"--recipe: expected a policy's name, got {self.recipe!r}")


def card_table(names: Sequence[str], split: str = "test") -> str:
    """Table I (Markdown) of the named policies, from their cards' ``split`` results."""
    results = {name: pretrained.card(name).results[split] for name in names if split in pretrained.card(name).results}
    if not results:
        return f"(no card records {split} results)"
    return format_table(results, paper=True)  # the paper's numbers beside the policies named A, B, C


def recipe_table(name: str) -> str:
    """The recipe steps that made ``name`` (Markdown): what each wrote and its wall clock."""
    card = pretrained.card(name)
    lines = ["| step | output | minutes |", "|---|---|---|"]
    for step in card.training.get("stages", []):
        lines.append(f"| {step['kind']} | {Path(step['output']).name} | {step['seconds'] / 60:.1f} |")
    lines.append(f"| total | | {card.training.get('seconds', 0.0) / 60:.1f} |")
    return "\n".join(lines)


def run(config: ListConfig) -> str:
    """The text of ``config``: every shipped policy and Table I from their cards, or the recipe of one.

    Raises:
        ConfigError: ``--recipe`` names no shipped policy.
    """
    names = pretrained.list()
    if config.recipe is not None:
        if config.recipe not in names:
            raise ConfigError(f"--recipe: no shipped policy named {config.recipe!r}; shipped: "
                              f"{', '.join(names) or 'none'}")
        return recipe_table(config.recipe)
    lines = []
    for name in names:
        card = pretrained.card(name)
        settings = ", ".join(f"{k}={v}" for k, v in card.evaluation.to_dict().items())
        lines.append(f"{name}: task {card.task}, {card.parameters:,} parameters, sha256 {card.sha256[:12]}; {settings}")
        if card.description:
            lines.append(f"    {card.description}")
    lines += ["", card_table(names, config.split)]
    for name in names:
        result = pretrained.card(name).results.get(config.split, {})
        if "paired" in result:
            lines.append(format_paired(name, result["paired"]))
    return "\n".join(lines) if names else "no policy ships yet"


def build_parser() -> argparse.ArgumentParser:
    """The command line: one option per field of :class:`ListConfig`."""
    return parser_of(ListConfig, prog=PROG, description=ListConfig.__doc__)


def main(argv: Optional[Sequence[str]] = None) -> str:
    parser = build_parser()
    config = parse_config(parser, ListConfig, argv)
    try:
        text = run(config)
    except ConfigError as err:
        parser.error(str(err))
    print(text)
    return text


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
