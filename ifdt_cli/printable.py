"""Text from files made safe and short enough to print on a terminal.

Messages quote what a file holds (topic names, column headers, layout names, paths). A hostile or
broken file can hold terminal escape codes, or so many names that one error line grows to
megabytes. Everything the CLI prints as an error or a warning goes through :func:`printable`;
listings that are meant to be long (`ifdt info`) go through :func:`escape` only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

#: items of a comma-separated list shown before "... and N more"
MAX_ITEMS = 10
#: characters of one value (a run without spaces) shown before it is cut with "…"
MAX_VALUE = 100
#: characters of a whole message (its fix, what to do, is kept whole up to a third of that)
MAX_MESSAGE = 1500
#: a message longer than twice this is read only in a window at each end (its middle is counted)
WINDOW = 20_000

SEPARATOR = ", "
#: where an IfdtError's message ends and its fix begins (errors.compose)
FIX = " Fix: "
#: C0 and C1 controls, DEL, lone surrogates (undecodable bytes of a file name) and the invisible
#: format characters that reorder or hide text (bidirectional overrides, zero-width marks)
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u061c\u200b-\u200f\u2028-\u202e\u2060-\u2069\ufeff"
                      "\ufff9-\ufffb\ud800-\udfff]")
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}
#: where the last item of a list ends: punctuation before a space or the end of the text
_ITEM_END = re.compile(r"[.;:](?: |$)")
_LONG_VALUE = re.compile(r"\S{%d,}" % (MAX_VALUE + 1))


def escape(text: str) -> str:
    """Control and invisible format characters as visible escapes (``\\x1b``, ``\\u202e``)."""
    return _CONTROL.sub(_escape_char, text)


def printable(text: str) -> str:
    """One line fit for a terminal: long lists and values cut, control characters escaped.
    The fix is shortened on its own, so that a long message never pushes it out of view."""
    body, sep, fix = text.rpartition(FIX)
    if not sep:
        body, fix = text, ""
    fix = _cut(_shorten(fix), MAX_MESSAGE // 3)
    return escape(_cut(_shorten(body), MAX_MESSAGE - len(sep) - len(fix)) + sep + fix)


def _shorten(text: str) -> str:
    return _cut_values(_collapse_lists(text))


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _escape_char(match: re.Match) -> str:
    char = match.group()
    code = ord(char)
    return _NAMED.get(char) or (f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}")


@dataclass(frozen=True)
class _Hidden:
    """Items of a very long message that were counted, not read."""

    count: int


def _pieces(text: str) -> list[str | _Hidden]:
    """The text split at list separators; of a very long text only the two ends are split and
    the items between them are one _Hidden (so the work and memory stay bounded)."""
    if len(text) <= 2 * WINDOW:
        return list(text.split(SEPARATOR))
    head_end = text.rfind(SEPARATOR, 0, WINDOW)
    tail_start = text.find(SEPARATOR, len(text) - WINDOW)
    if tail_start < 0:          # the last item is longer than the window
        tail_start = text.rfind(SEPARATOR)
    if head_end < 0 or tail_start <= head_end:
        return [text[:WINDOW], _Hidden(1), text[-WINDOW:]]
    middle = text.count(SEPARATOR, head_end + len(SEPARATOR), tail_start) + 1
    return [*text[:head_end].split(SEPARATOR), _Hidden(middle), *text[tail_start + len(SEPARATOR):].split(SEPARATOR)]


def _weight(piece: str | _Hidden) -> int:
    return piece.count if isinstance(piece, _Hidden) else 1


def _is_item(piece: str | _Hidden) -> bool:
    """A piece inside a list: no sentence punctuation (a piece with some ends the list)."""
    return isinstance(piece, _Hidden) or not _ITEM_END.search(piece)


def _collapse_lists(text: str) -> str:
    """Every comma-separated list of more than MAX_ITEMS items as its first items and
    "... and N more"; prose with a few commas is left as it is."""
    pieces = _pieces(text)
    if sum(map(_weight, pieces)) <= MAX_ITEMS + 1:
        return text
    out: list[str] = []
    start = 0
    while start < len(pieces):
        # a list runs from pieces[start] over the item-like pieces to the one that ends it
        end = start + 1
        while end < len(pieces) - 1 and _is_item(pieces[end]):
            end += 1
        run = pieces[start:end + 1]
        items = sum(map(_weight, run))
        if items > MAX_ITEMS + 1:
            shown = []
            for piece in run[:MAX_ITEMS]:
                if isinstance(piece, _Hidden):
                    break
                shown.append(piece)
            last = run[-1]
            stop = _ITEM_END.search(last) if isinstance(last, str) else None
            out.extend(shown)
            out.append(f"... and {items - len(shown):,} more{last[stop.start():] if stop else ''}")
        else:
            out.extend("…" if isinstance(p, _Hidden) else p for p in run)
        start = end + 1
    return SEPARATOR.join(out)


def _cut_values(text: str) -> str:
    """Every value longer than MAX_VALUE cut with "…", keeping the punctuation that ends it."""
    def cut(match: re.Match) -> str:
        value = match.group()
        kept = value.rstrip(".,;:)'\"")
        return kept[:MAX_VALUE] + "…" + value[len(kept):]
    return _LONG_VALUE.sub(cut, text)
