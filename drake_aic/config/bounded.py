"""Bounded YAML input: every config file, ``--set`` value and ``--grid`` list is sized
before it is parsed.

A config file is refused before it is parsed when it is not a regular file (a FIFO, a
device), when it is larger than :data:`MAX_CONFIG_BYTES`, or when it is not UTF-8 text.
Its YAML is then read once as a stream of events (PyYAML's parser: no recursion, no
values built) and refused when its nesting is deeper than :data:`MAX_DEPTH`, when its
aliases would expand it to more than :data:`MAX_NODES` values (a "billion laughs"
file), when a mapping has a key twice (YAML would keep the last one silently) or when a
root key starts with ``_`` (Drake's loader drops those silently). Only then is it
loaded. Every message is one line and quotes at most a short excerpt.
"""

import os
import stat

import yaml

from drake_aic.runs.status import excerpt

#: The largest config file read (bytes): a scenario is a few kB.
MAX_CONFIG_BYTES = 1 << 20
#: The largest ``--set`` value or ``--grid`` list (characters).
MAX_VALUE_CHARS = 64 << 10
#: The most values (scalars and collections) a YAML text may expand to, aliases included.
MAX_NODES = 100_000
#: The deepest nesting of lists and mappings, aliases expanded (a scenario needs 4).
MAX_DEPTH = 32

_PARSER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_config_text(path, what: str) -> str:
    """The text of config file ``path``, refused (ValueError naming ``what``) before it is
    read when it is not a path, missing, a folder, not a regular file or too large."""
    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"{what}: {excerpt(path)} is not a file path; allowed: a YAML file's path (a str)")
    path = os.fspath(path)
    if not isinstance(path, str) or not path:
        raise ValueError(f"{what}: {excerpt(path)} is not a file path; allowed: a YAML file's path (a str)")
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ValueError(f"{what}: {excerpt(path)} does not exist; allowed: a YAML file") from None
    except (OSError, ValueError) as e:
        raise ValueError(f"{what}: {excerpt(path)} cannot be read ({type(e).__name__}); allowed: a readable YAML file") from None
    if stat.S_ISDIR(info.st_mode):
        raise ValueError(f"{what}: {excerpt(path)} is a folder; allowed: a YAML file")
    if not stat.S_ISREG(info.st_mode):
        raise ValueError(f"{what}: {excerpt(path)} is not a regular file (a FIFO, device or socket would be read without "
                         "end); allowed: a YAML file")
    if info.st_size > MAX_CONFIG_BYTES:
        raise ValueError(f"{what}: {excerpt(path)} is {info.st_size:,} bytes; allowed: at most {MAX_CONFIG_BYTES:,} bytes "
                         "(a scenario is a few kB)")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as e:
        raise ValueError(f"{what}: {excerpt(path)} cannot be read ({e.strerror or type(e).__name__}); allowed: a "
                         "readable YAML file") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ValueError(f"{what}: {excerpt(path)} is over {MAX_CONFIG_BYTES:,} bytes; allowed: at most "
                         f"{MAX_CONFIG_BYTES:,} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{what}: {excerpt(path)} is not UTF-8 text (byte {e.start}); allowed: a YAML file") from None
    if "\x00" in text:
        raise ValueError(f"{what}: {excerpt(path)} holds NUL bytes (a binary file?); allowed: a YAML file")
    return text


def yaml_problem(error) -> str:
    """PyYAML's problem text and (1-based) line and column, in one short line."""
    problem = getattr(error, "problem", None) or (str(error).splitlines() or [type(error).__name__])[0]
    mark = getattr(error, "problem_mark", None)
    problem = problem if len(problem) <= 120 else problem[:100] + "..."
    return f"{problem} at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else problem


class _Open:
    __slots__ = ("size", "depth", "anchor", "mapping", "key_next", "keys", "root")

    def __init__(self, anchor, mapping, root):
        self.size, self.depth, self.anchor = 1, 0, anchor
        self.mapping, self.key_next, self.keys, self.root = mapping, True, set(), root


def check_yaml_text(text: str, what: str, *, root_underscore: bool = True, syntax: bool = True) -> None:
    """ValueError naming ``what`` when ``text`` is not YAML, nests deeper than
    :data:`MAX_DEPTH`, expands (aliases included) to more than :data:`MAX_NODES` values,
    repeats a key in a mapping, or (``root_underscore``) has a root key starting with ``_``.
    Reads the events only: nothing is built. ``syntax`` False leaves a YAML syntax error to
    the caller's own message (the bounds found before it still apply)."""
    anchors: dict = {}
    stack: list[_Open] = []
    documents = 0

    def add(size, depth, event, key=None):
        if not stack:
            return
        top = stack[-1]
        top.size += size
        top.depth = max(top.depth, depth + 1)
        if top.size > MAX_NODES:
            raise ValueError(f"{what}: expands to more than {MAX_NODES:,} values (aliases included) at line "
                             f"{event.start_mark.line + 1}; allowed: at most {MAX_NODES:,} (a scenario needs a few hundred)")
        if top.depth + len(stack) - 1 > MAX_DEPTH:
            raise ValueError(f"{what}: nests deeper than {MAX_DEPTH} levels at line {event.start_mark.line + 1}; allowed: "
                             f"at most {MAX_DEPTH} (a scenario needs 4)")
        if top.mapping:
            if top.key_next and key is not None and key != "<<":
                if key in top.keys:
                    raise ValueError(f"{what}: the key {excerpt(key, 40)} is given twice in one mapping (line "
                                     f"{event.start_mark.line + 1}); YAML would keep the last silently; allowed: each key once")
                top.keys.add(key)
                if top.root and root_underscore and key.startswith("_"):
                    raise ValueError(f"{what}: the root key {excerpt(key, 40)} starts with '_' (line {event.start_mark.line + 1}), "
                                     "which Drake's loader drops silently; allowed: the scenario's groups (robot, task, "
                                     "aic, ...) and controller")
            top.key_next = not top.key_next

    try:
        for event in yaml.parse(text, Loader=_PARSER):
            if isinstance(event, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    raise ValueError(f"{what}: holds more than one YAML document (a second '---' at line "
                                     f"{event.start_mark.line + 1}); allowed: one mapping")
            elif isinstance(event, yaml.ScalarEvent):
                if event.anchor is not None:
                    anchors[event.anchor] = (1, 0)
                add(1, 0, event, key=event.value)
            elif isinstance(event, yaml.AliasEvent):
                if event.anchor not in anchors:
                    raise ValueError(f"{what}: the alias *{excerpt(event.anchor, 30)[1:-1]} at line {event.start_mark.line + 1} "
                                     "names no finished anchor (undefined or recursive); allowed: an alias of an earlier anchor")
                size, depth = anchors[event.anchor]
                add(size, depth, event, key=None)
            elif isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                stack.append(_Open(event.anchor, isinstance(event, yaml.MappingStartEvent), root=not stack))
                if len(stack) > MAX_DEPTH:
                    raise ValueError(f"{what}: nests deeper than {MAX_DEPTH} levels at line {event.start_mark.line + 1}; "
                                     f"allowed: at most {MAX_DEPTH} (a scenario needs 4)")
            elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                done = stack.pop()
                if done.anchor is not None:
                    anchors[done.anchor] = (done.size, done.depth)
                add(done.size, done.depth, event, key=None)
    except yaml.YAMLError as e:
        if syntax:
            raise ValueError(f"{what}: not valid YAML: {yaml_problem(e)}") from None
    except RecursionError:
        raise ValueError(f"{what}: nests too deeply to read; allowed: at most {MAX_DEPTH} levels") from None


def check_value_text(text: str, what: str) -> None:
    """A ``--set`` value's or a ``--grid`` list's text: one line, at most
    :data:`MAX_VALUE_CHARS` characters (ValueError naming ``what`` otherwise)."""
    if "\n" in text or "\r" in text:
        raise ValueError(f"{what}: {excerpt(text, 60)} has more than one line (YAML would read the first and drop the "
                         "rest); allowed: one line, one --set per field")
    if len(text) > MAX_VALUE_CHARS:
        raise ValueError(f"{what}: the value is {len(text):,} characters; allowed: at most {MAX_VALUE_CHARS:,} "
                         "(use --config FILE for large values)")
