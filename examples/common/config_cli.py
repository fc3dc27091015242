"""A command line generated from a frozen dataclass config: one field, one option, one help text.

A stage's config is a frozen dataclass whose fields are declared with :func:`option`; the
dataclass validates itself once, in ``__post_init__``. :func:`build_parser` turns it into an
``argparse`` parser (``--field-name`` for every field, its help, its default) and
:func:`parse_config` turns a command line into the config, reporting a config the dataclass
refuses as a usage error (exit status 2), like any bad argument. The pipeline builds the same
configs in Python and never goes through argv.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Greeting:
    ...     name: str = option("world", "who to greet")
    ...     times: int = option(1, "how often", type=int)
    ...     loud: bool = option(False, "shout")
    ...     def __post_init__(self):
    ...         if self.times < 1:
    ...             raise ValueError(f"times must be >= 1, got {self.times}")
    >>> parse_config(build_parser(Greeting, prog="greet"), Greeting, ["--times", "2", "--loud"])
    Greeting(name='world', times=2, loud=True)
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any, Optional, Sequence, TypeVar

__all__ = ["option", "build_parser", "parse_config", "config_to_dict", "flag_of", "ConfigError"]

Config = TypeVar("Config")


class ConfigError(ValueError):
    """A valid config that cannot run here: a missing file, a checkpoint of the wrong kind.

    ``run(config)`` raises it; a command reports it as a usage error, like a bad argument.
    """


def option(default: Any, help_text: str, **argparse_options: Any) -> Any:
    """A config field with its command-line help and ``argparse`` options (``type``, ``nargs``, ``choices``, ...).

    A ``False`` default makes a flag (``store_true``); list values are stored as tuples, so
    configs stay hashable and immutable.
    """
    if not help_text:
        raise ValueError("every config field needs a help text")
    return dataclasses.field(default=default, metadata={"help": help_text, "argparse": argparse_options})


def flag_of(name: str) -> str:
    """The command-line flag of a field: ``seed_offset`` -> ``--seed-offset``."""
    return "--" + name.replace("_", "-")


def build_parser(config_class: type, *, prog: str, description: str = "") -> argparse.ArgumentParser:
    """An ``argparse`` parser with one option per field of ``config_class``, defaults shown in the help."""
    parser = argparse.ArgumentParser(prog=prog, description=description,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for field in dataclasses.fields(config_class):
        if "help" not in field.metadata:
            raise TypeError(f"{config_class.__name__}.{field.name} is not declared with option(): it has no help text")
        kwargs = dict(field.metadata["argparse"])
        if field.default is False and "action" not in kwargs:
            kwargs["action"] = "store_true"
        default = field.default
        if isinstance(default, tuple) and kwargs.get("action") == "append":
            default = []  # argparse appends to a list of its own
        parser.add_argument(flag_of(field.name), dest=field.name, default=default, help=field.metadata["help"],
                            **kwargs)
    return parser


def _frozen(value: Any) -> Any:
    """Lists (argparse's ``nargs`` and ``append``) as tuples, recursively."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    return value


def parse_config(parser: argparse.ArgumentParser, config_class: type[Config],
                 argv: Optional[Sequence[str]] = None) -> Config:
    """The config of a command line; a value the config refuses exits with its message (status 2)."""
    args = parser.parse_args(argv)
    values = {field.name: _frozen(getattr(args, field.name)) for field in dataclasses.fields(config_class)}
    try:
        return config_class(**values)
    except ValueError as err:
        parser.error(str(err))
        raise  # unreachable: parser.error exits


def config_to_dict(config: Any) -> dict:
    """A config as plain JSON data (tuples as lists, paths as strings), e.g. for a manifest."""
    def plain(value: Any) -> Any:
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, Path):
            return str(value)
        return value

    return {field.name: plain(getattr(config, field.name)) for field in dataclasses.fields(config)}
