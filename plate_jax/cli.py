"""Flag parsing for train.py and evaluate.py: an override of a config field that does not exist is a one-line error
naming it and the fields beside it, not a traceback."""

from __future__ import annotations

import difflib
import re
import sys

from absl import app, flags
from ml_collections import config_dict

CONFIG = re.compile(r"^--?config(?:=(.*))?$")
OVERRIDE = re.compile(r"^--?config\.([^=]+)")


def parse_flags(argv: list[str]) -> list[str]:
    """absl's parsing, for app.run(main, flags_parser=parse_flags); exits with one line on an unknown config field."""
    try:
        return app.parse_flags_with_usage(argv)
    except (KeyError, AttributeError):
        message = unknown_field(argv)
        if message is None:
            raise
        sys.exit(f"error: {message}")


def unknown_field(argv: list[str]) -> str | None:
    """What is wrong with the first --config.FIELD override in argv that the --config file's config lacks (None when
    every override names a field)."""
    config = _config(argv)
    if config is None:
        return None
    for path in [match.group(1) for match in map(OVERRIDE.match, argv[1:]) if match]:
        node, names = config, path.split(".")
        for depth, name in enumerate(names):
            section = ".".join(["config", *names[:depth]])
            if not isinstance(node, config_dict.ConfigDict):
                return f"--config.{path}: {section} is a value ({node!r}), not a section with fields"
            if name not in node:
                fields = sorted(node.keys())
                close = difflib.get_close_matches(name, fields, n=3)
                hint = f"did you mean {' or '.join(close)}? " if close else ""
                return f"--config.{path}: {section} has no field {name!r} ({hint}its fields: {', '.join(fields)})"
            node = node[name]
    return None


def _config(argv: list[str]) -> config_dict.ConfigDict | None:
    """The config that argv's --config flag names, before any override (None without the flag)."""
    for arg, following in zip(argv, [*argv[1:], ""], strict=True):
        match = CONFIG.match(arg)
        if match:
            return flags.FLAGS["config"].parser.parse(match.group(1) or following)
    return None
