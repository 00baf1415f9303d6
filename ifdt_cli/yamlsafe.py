"""The one YAML loader for text that comes from files: layouts, the `ifdt.layout` record of an
MCAP, the metadata of a results file.

PyYAML's safe loader builds no Python objects, but it still expands aliases: a 500-byte file of
nested aliases ("billion laughs") becomes gigabytes as soon as the result is printed or walked.
This loader refuses anchors and aliases from the event stream, before any node exists, and bounds
the size and the nesting of a document, so that parsing a hostile file takes milliseconds and
little memory. Layouts and metadata never need anchors.
"""

from __future__ import annotations

from typing import Any

import yaml

#: largest YAML text accepted [characters]; a layout of the largest pad count is ~20 KB
MAX_CHARS = 1 << 20
#: deepest nesting of mappings and lists accepted (a layout nests 4 levels)
MAX_DEPTH = 50


class UnsafeYAMLError(yaml.MarkedYAMLError):
    """YAML refused for what it could do to the reader, not for its syntax; ``problem`` says
    what (to follow "the layout ..."), ``fix`` what to write instead."""

    def __init__(self, problem: str, fix: str, mark: yaml.Mark | None = None):
        super().__init__(problem=problem, problem_mark=mark)
        self.fix = fix


#: the libyaml parser where PyYAML was built with it (about 10 times faster), else PyYAML's own
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_OPENS = (yaml.MappingStartEvent, yaml.SequenceStartEvent)
_CLOSES = (yaml.MappingEndEvent, yaml.SequenceEndEvent)


def _check_events(text: str) -> None:
    """Refuse anchors, aliases and deep nesting from the event stream, before any node exists."""
    depth = 0
    for event in yaml.parse(text, Loader=_LOADER):
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            raise UnsafeYAMLError(
                "uses a YAML anchor or alias (&name / *name)",
                "write every value out in full; anchors and aliases are refused because a few "
                "of them can expand a small file into gigabytes.", event.start_mark)
        if isinstance(event, _OPENS):
            depth += 1
            if depth > MAX_DEPTH:
                raise UnsafeYAMLError(f"nests lists or mappings more than {MAX_DEPTH} levels deep",
                                      "flatten the document (a layout nests 4 levels).", event.start_mark)
        elif isinstance(event, _CLOSES):
            depth -= 1


def load_yaml(text: str) -> Any:
    """Parse one YAML document from text that came from a file.

    Raises yaml.YAMLError: a syntax error as PyYAML reports it (with ``problem_mark``), or an
    UnsafeYAMLError for anchors and aliases, nesting beyond MAX_DEPTH, a text longer than
    MAX_CHARS, or a scalar its constructor cannot convert (an integer with more digits than
    Python converts, an impossible date).
    """
    if len(text) > MAX_CHARS:
        raise UnsafeYAMLError(f"is {len(text):,} characters long, more than the {MAX_CHARS:,} accepted",
                              "give the YAML of a layout (a few KB); this is not one.")
    _check_events(text)
    try:
        # no alias is left to expand and the nesting is bounded: the plain safe load is safe now
        return yaml.load(text, Loader=_LOADER)
    except ValueError as err:
        # the constructors' own conversions: int() refuses more than sys.get_int_max_str_digits()
        # digits (Python >= 3.11), a date like 2024-13-45 is refused by datetime
        if "digits" in str(err):
            raise UnsafeYAMLError("holds a number with too many digits",
                                  "write numbers with at most a few dozen digits.") from err
        raise UnsafeYAMLError(f"holds a value that cannot be converted ({err})",
                              "quote the value if it is text, or correct it.") from err


class _Dumper(yaml.SafeDumper):
    """The safe dumper, writing a value that appears twice in full both times: its output must
    load with :func:`load_yaml`, which refuses the anchors PyYAML would write instead."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def dump_yaml(data: Any) -> str:
    """YAML text of plain data (mappings in their order) that :func:`load_yaml` reads back."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False)
