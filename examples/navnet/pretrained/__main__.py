"""``python -m examples.navnet.pretrained``: what ships, and Table I as the model cards record it.

::

    python -m examples.navnet.pretrained                 # every shipped policy, its settings and results
    python -m examples.navnet.pretrained --split val     # the validation results instead of the test ones
    python -m examples.navnet.pretrained --recipe A      # the recipe steps that made A, with their wall clock
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.navnet import pretrained
from examples.navnet.evaluation.table import format_paired, format_table

PROG = "python -m examples.navnet.pretrained"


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


def main(argv: Optional[Sequence[str]] = None) -> str:
    p = argparse.ArgumentParser(prog=PROG,
                                description="List the shipped NavNet policies and the results their model cards record.")
    p.add_argument("--split", choices=("val", "test"), default="test", help="which recorded results to tabulate")
    p.add_argument("--recipe", metavar="NAME", default=None, help="print the recipe steps that made NAME instead")
    args = p.parse_args(argv)
    names = pretrained.list()
    if args.recipe is not None:
        if args.recipe not in names:
            p.error(f"--recipe: no shipped policy named {args.recipe!r}; shipped: {', '.join(names) or 'none'}")
        text = recipe_table(args.recipe)
        print(text)
        return text
    lines = []
    for name in names:
        card = pretrained.card(name)
        settings = ", ".join(f"{k}={v}" for k, v in card.evaluation.to_dict().items())
        lines.append(f"{name}: task {card.task}, {card.parameters:,} parameters, sha256 {card.sha256[:12]}; {settings}")
        if card.description:
            lines.append(f"    {card.description}")
    lines += ["", card_table(names, args.split)]
    for name in names:
        result = pretrained.card(name).results.get(args.split, {})
        if "paired" in result:
            lines.append(format_paired(name, result["paired"]))
    text = "\n".join(lines) if names else "no policy ships yet"
    print(text)
    return text


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
