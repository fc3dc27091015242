"""A command line generated from a frozen dataclass config: one field, one option, one help text.

A stage's config is a frozen dataclass whose fields are declared with :func:`option`; the
dataclass validates itself once, in ``__post_init__``. :func:`build_parser` turns it into an
``argparse`` parser (``--field-name`` for every field, its help, its default) and
:func:`parse_config` turns a command line into the config, reporting a config the dataclass
refuses as a usage error (exit status 2), like any bad argument. The pipeline builds the same
configs in Python and never goes through argv.

A config can also live in a file: :func:`write_config` writes one (JSON, atomically),
:func:`load_config` reads one back, and every generated parser takes ``--config FILE`` (JSON, or
TOML where :mod:`tomllib` exists), whose keys are field names; options given on the command line
override the file's values. That is how a config crosses into other processes (``torchrun``).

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
import copy
import dataclasses
import difflib
import json
import numbers
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from examples.common.integrity import atomic_write

__all__ = [
    "CONFIG_FLAG",
    "ConfigError",
    "all_paths",
    "build_parser",
    "check_choice",
    "check_field",
    "check_fields",
    "check_sequence",
    "config_from_dict",
    "config_to_dict",
    "flag_of",
    "load_config",
    "one_or_more_paths",
    "option",
    "parse_config",
    "read_config_file",
    "write_config",
]

Config = TypeVar("Config")

#: The option of every generated parser that reads field values from a file.
CONFIG_FLAG = "--config"
_CONFIG_DEST = "config_file"  # the namespace attribute of CONFIG_FLAG (not a field)
_UNSET = object()  # a field the command line left to the config file


class ConfigError(ValueError):
    """A valid config that cannot run here: a missing file, a checkpoint of the wrong kind.

    ``run(config)`` raises it; a command reports it as a usage error, like a bad argument.
    """


def option(default: Any, help_text: str, *, positional: bool = False, **argparse_options: Any) -> Any:
    """A config field with its command-line help and ``argparse`` options (``type``, ``nargs``, ``choices``, ...).

    A ``False`` default makes a flag (``store_true``); list values are stored as tuples, so
    configs stay hashable and immutable. A ``positional`` field is an argument without a flag
    (``train DIR``, not ``--train DIR``; ``nargs="*"`` for several); it may be left out where
    ``--config FILE`` gives it, so the config itself must refuse a missing one.
    """
    if not help_text:
        raise ValueError("every config field needs a help text")
    return dataclasses.field(default=default, metadata={"help": help_text, "argparse": argparse_options,
                                                        "positional": positional})


def flag_of(name: str) -> str:
    """The command-line flag of a field: ``seed_offset`` -> ``--seed-offset``."""
    return "--" + name.replace("_", "-")


def build_parser(config_class: type, *, prog: str, description: str = "") -> argparse.ArgumentParser:
    """An ``argparse`` parser with one option per field of ``config_class``, defaults shown in the help.

    It also takes ``--config FILE`` (see :func:`parse_config`), unless a field is itself named ``config``.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    fields = dataclasses.fields(config_class)
    for field in fields:
        if "help" not in field.metadata:
            raise TypeError(f"{config_class.__name__}.{field.name} is not declared with option(): it has no help text")
        kwargs = dict(field.metadata["argparse"])
        if field.default is False and "action" not in kwargs:
            kwargs["action"] = "store_true"
        default = field.default
        if isinstance(default, tuple) and kwargs.get("action") == "append":
            default = []  # argparse appends to a list of its own
        if field.metadata.get("positional"):
            kwargs.setdefault("nargs", "?")  # never "+": the file may give it
            parser.add_argument(field.name, default=default, help=field.metadata["help"], **kwargs)
        else:
            parser.add_argument(flag_of(field.name), dest=field.name, default=default, help=field.metadata["help"],
                                **kwargs)
    if CONFIG_FLAG not in (flag_of(field.name) for field in fields):
        parser.add_argument(CONFIG_FLAG, dest=_CONFIG_DEST, type=Path, default=None, metavar="FILE",
                            help="read the options from a JSON (or TOML) file whose keys are the field names "
                                 "(seed_offset for --seed-offset); options given here override the file's")
    return parser


def _frozen(value: Any) -> Any:
    """Lists (argparse's ``nargs`` and ``append``) as tuples, recursively."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    return value


def parse_config(parser: argparse.ArgumentParser, config_class: type[Config],
                 argv: Sequence[str] | None = None) -> Config:
    """The config of a command line; a value the config refuses exits with its message (status 2).

    With ``--config FILE`` the fields the file names take its values, unless the command line
    gives them too (a file's key that is no field, or a file that cannot be read, is a usage
    error); the file may then supply the options the parser requires.
    """
    path = _config_file_in(parser, argv)
    if path is None:
        args = parser.parse_args(argv)
        values = {field.name: _frozen(getattr(args, field.name)) for field in dataclasses.fields(config_class)}
    else:
        try:
            from_file = _known_fields(config_class, read_config_file(path), f"{CONFIG_FLAG} {path}")
        except ConfigError as err:
            parser.error(str(err))
        values = _parse_over_file(parser, config_class, argv, from_file)
    try:
        return config_class(**values)
    except ValueError as err:
        parser.error(str(err))
        raise  # unreachable: parser.error exits


class _Lenient(argparse.ArgumentParser):
    """A parser that raises instead of exiting, for the first look at a command line."""

    def error(self, message: str):
        raise argparse.ArgumentError(None, message)


def _config_file_in(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> Path | None:
    """The ``--config`` of ``argv`` (None without one, or where the parser takes none), before the full parse.

    The full parse needs it first: what the file gives, the command line need not. The first
    look reads ``argv`` with copies of the parser's options, unchecked and none required, so
    an abbreviation or an option's values are taken exactly as the full parse takes them.
    """
    if not any(action.dest == _CONFIG_DEST for action in parser._actions):
        return None
    first = _Lenient(prog=parser.prog, add_help=False, allow_abbrev=parser.allow_abbrev, exit_on_error=False)
    for action in parser._actions:
        if action.option_strings and not isinstance(action, argparse._HelpAction):
            lenient = copy.copy(action)
            lenient.required, lenient.type, lenient.choices, lenient.default = False, None, None, None
            first._add_action(lenient)
    try:
        known, _ = first.parse_known_args(argv)
    except argparse.ArgumentError:
        return None  # the full parse reports it
    path = getattr(known, _CONFIG_DEST)
    return None if path is None else Path(path)


def _parse_over_file(parser: argparse.ArgumentParser, config_class: type, argv: Sequence[str] | None,
                     from_file: dict) -> dict:
    """The field values of ``argv`` parsed over ``from_file``: an option given on the command line wins.

    The file's fields start as a marker in the namespace (an empty list for ``append`` options),
    which argparse leaves alone unless the option is given, and are not required meanwhile. A
    positional argument left out is set to its default all the same, so that default is the marker.
    """
    actions = {action.dest: action for action in parser._actions if action.dest in from_file}
    appends = {dest for dest, action in actions.items() if isinstance(action, argparse._AppendAction)}
    namespace = argparse.Namespace(**{dest: [] if dest in appends else _UNSET for dest in actions})
    saved = {dest: (action.required, action.default) for dest, action in actions.items()}
    for action in actions.values():
        action.required = False
        if not action.option_strings:
            action.default = _UNSET
    try:
        args = parser.parse_args(argv, namespace)
    finally:
        for dest, action in actions.items():
            action.required, action.default = saved[dest]
    values = {}
    for field in dataclasses.fields(config_class):
        value = getattr(args, field.name)
        if field.name in from_file and (value is _UNSET or (field.name in appends and value == [])):
            value = from_file[field.name]
        values[field.name] = _frozen(value)
    return values


def check_field(parse: Callable[[str], Any], value: Any, name: str) -> Any:
    """``value`` checked by the command line's own parser of the field; the parsed value (None stays None).

    For ``__post_init__``: a number passes if its text passes ``parse`` (so ``1`` becomes ``1.0``
    for a float option, and a numpy number a Python one); a bool or anything but a number is
    refused, naming the option.

    Example:
        >>> from examples.common.cli import positive_int
        >>> check_field(positive_int, 3, "epochs")
        3
        >>> check_field(positive_int, 0, "epochs")
        Traceback (most recent call last):
        ...
        ValueError: --epochs: expected a positive integer, got 0
    """
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy numbers are Real too
        raise ValueError(f"{flag_of(name)}: expected a number, got {value!r}")
    try:
        return parse(str(value))
    except argparse.ArgumentTypeError as err:
        raise ValueError(f"{flag_of(name)}: {err}") from None


def check_choice(value: Any, choices: Sequence, name: str) -> Any:
    """``value`` if it is one of ``choices`` (None stays None), else a ValueError naming the option.

    Example:
        >>> check_choice("val", ("train", "val"), "split")
        'val'
    """
    if value is not None and value not in choices:
        raise ValueError(f"{flag_of(name)} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def check_sequence(values: Any, name: str, *, parse: Callable[[str], Any] | None = None,
                   choices: Sequence | None = None, min_count: int = 1) -> tuple:
    """The values of a list option (``nargs``) as a tuple, each checked: by its parser, or among ``choices``.

    For ``__post_init__``: text or a single value is no list, and fewer than ``min_count``
    values (one, as ``nargs="+"`` asks) is refused; each message names the option.

    Example:
        >>> from examples.common.cli import seed_value
        >>> check_sequence([3, 4], "seeds", parse=seed_value)
        (3, 4)
        >>> check_sequence(["D"], "tasks", choices=("A", "B"))
        Traceback (most recent call last):
        ...
        ValueError: --tasks must be one of 'A', 'B', got 'D'
    """
    if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple)):
        raise ValueError(f"{flag_of(name)}: expected a list, got {values!r}")
    if len(values) < min_count:
        raise ValueError(f"{flag_of(name)}: expected at least {min_count} value(s), got {len(values)}")
    if parse is not None:
        return tuple(check_field(parse, value, name) for value in values)
    if choices is not None:
        return tuple(check_choice(value, choices, name) for value in values)
    return tuple(values)


def one_or_more_paths(value: Any, label: str) -> Path | tuple[Path, ...] | None:
    """A field of one path or several: a single one (alone or in a one-item list) as a
    :class:`~pathlib.Path`, several as a tuple of them, none (None or an empty list) as None.

    A single path stays a path, so that a config of one directory records what it did before
    several were allowed.

    Example:
        >>> one_or_more_paths(["data/a"], "train"), one_or_more_paths(("a", "b"), "train")
        (PosixPath('data/a'), (PosixPath('a'), PosixPath('b')))
    """
    if value is None or isinstance(value, (str, os.PathLike)):
        return None if value is None else Path(value)
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, (str, os.PathLike)) for v in value):
        raise ValueError(f"{label}: expected a path or a list of paths, got {value!r}")
    paths = tuple(Path(v) for v in value)
    return None if not paths else paths[0] if len(paths) == 1 else paths


def all_paths(value: Path | tuple[Path, ...] | None) -> tuple[Path, ...]:
    """The paths of a :func:`one_or_more_paths` field as a tuple (none for None)."""
    return () if value is None else value if isinstance(value, tuple) else (value,)


def check_fields(config: Any, *, required: Sequence[str] = (), paths: Sequence[str] = (),
                 numbers: Sequence[tuple[str, Callable[[str], Any]]] = (), choices: Sequence[tuple[str, Sequence]] = (),
                 switches: Sequence[str] = (), path_lists: Sequence[str] = ()) -> None:
    """Check and normalise the fields of a frozen ``config`` in place, each by the command line's own rule.

    For ``__post_init__``, so that a config made in Python or read from a file is held to what
    its command line allows: ``paths`` become :class:`~pathlib.Path` (None stays None),
    ``path_lists`` one path or a tuple of several (:func:`one_or_more_paths`),
    ``required`` may not be None, ``numbers`` pass their parser (:func:`check_field`),
    ``choices`` are among theirs and ``switches`` are bools. A message names the option (a
    positional argument by its name).

    Example:
        >>> from dataclasses import dataclass
        >>> from examples.common.cli import int_in
        >>> @dataclass(frozen=True)
        ... class Run:
        ...     out: Optional[Path] = option(None, "where", positional=True)
        ...     steps: int = option(1, "how many", type=int_in(1, 10))
        ...     def __post_init__(self):
        ...         check_fields(self, required=["out"], paths=["out"], numbers=[("steps", int_in(1, 10))])
        >>> Run("runs/a", 3)
        Run(out=PosixPath('runs/a'), steps=3)
        >>> Run(None)
        Traceback (most recent call last):
        ...
        ValueError: out is required
        >>> Run("runs/a", 11)
        Traceback (most recent call last):
        ...
        ValueError: --steps: expected an integer in [1, 10], got 11
    """
    positional = {f.name for f in dataclasses.fields(config) if f.metadata.get("positional")}

    def label(name: str) -> str:
        return name if name in positional else flag_of(name)

    for name in paths:
        value = getattr(config, name)
        if isinstance(value, (str, os.PathLike)):
            object.__setattr__(config, name, Path(value))
        elif value is not None:
            raise ValueError(f"{label(name)}: expected a path, got {value!r}")
    for name in path_lists:
        object.__setattr__(config, name, one_or_more_paths(getattr(config, name), label(name)))
    for name in required:
        if getattr(config, name) is None:
            raise ValueError(f"{label(name)} is required")
    for name, parse in numbers:
        object.__setattr__(config, name, check_field(parse, getattr(config, name), name))
    for name, allowed in choices:
        check_choice(getattr(config, name), allowed, name)
    for name in switches:
        if not isinstance(getattr(config, name), bool):
            raise ValueError(f"{label(name)}: expected True or False, got {getattr(config, name)!r}")


def _known_fields(config_class: type, data: Mapping[str, Any], source: str) -> dict:
    """``data`` with lists as tuples, or a :class:`ConfigError` naming a key that is no field of ``config_class``."""
    names = [field.name for field in dataclasses.fields(config_class)]
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(str(key).replace("-", "_"), names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"{source}: unknown key {key!r}: {config_class.__name__} has no such field{hint}")
    return {key: _frozen(value) for key, value in data.items()}


def config_from_dict(config_class: type[Config], data: Mapping[str, Any], *, source: str = "") -> Config:
    """The config of plain data (:func:`config_to_dict`'s, a file's): missing fields take their defaults.

    Raises:
        ConfigError: a key that is no field (named, from ``source``).
        ValueError: a value the config refuses.
    """
    return config_class(**_known_fields(config_class, data, source or config_class.__name__))


def read_config_file(path: Path | str) -> dict:
    """The table of a JSON file (TOML if its name ends in ``.toml``), unchecked.

    Raises:
        ConfigError: the file cannot be read, is not valid JSON/TOML, or is not a table.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{CONFIG_FLAG} {path}: cannot be read: {getattr(err, 'strerror', None) or err}") from None
    if path.suffix == ".toml":
        try:
            import tomllib
        except ImportError:  # Python < 3.11
            raise ConfigError(f"{CONFIG_FLAG} {path}: reading TOML needs Python 3.11 (tomllib); write JSON") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{CONFIG_FLAG} {path}: not valid TOML: {err}") from None
    else:
        try:
            data = json.loads(text)
        except ValueError as err:
            raise ConfigError(f"{CONFIG_FLAG} {path}: not valid JSON: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{CONFIG_FLAG} {path}: expected a table of field names and values, got "
                          f"{type(data).__name__}")
    return data


def load_config(path: Path | str, config_class: type[Config]) -> Config:
    """The config that :func:`write_config` wrote to ``path`` (or any JSON/TOML file of field names).

    Raises:
        ConfigError: an unreadable file or a key that is no field.
        ValueError: a value the config refuses.
    """
    return config_from_dict(config_class, read_config_file(path), source=f"{CONFIG_FLAG} {path}")


def write_config(path: Path | str, config: Any) -> Path:
    """Write ``config`` as JSON to ``path`` atomically (a crash leaves the old file or the new); the path."""
    path = Path(path)
    if path.suffix == ".toml":
        raise ValueError(f"{path}: write_config writes JSON (the standard library reads TOML but cannot write it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "w") as handle:
        handle.write(json.dumps(config_to_dict(config), indent=1) + "\n")
    return path


def config_to_dict(config: Any) -> dict:
    """A config as plain JSON data (tuples as lists, paths as strings), e.g. for a manifest."""
    def plain(value: Any) -> Any:
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, Path):
            return str(value)
        return value

    return {field.name: plain(getattr(config, field.name)) for field in dataclasses.fields(config)}
