"""S-expressions as the soccer servers speak them: a fast reader and a strict writer.

Grammar (what rcssserver3d sends and accepts)::

    message    := expression*
    expression := '(' (atom | expression)* ')'
    atom       := one or more of 0x21..0x7E except '(' and ')'

separated by optional whitespace (space, tab, CR, LF, FF, VT). Everything is
ASCII. :func:`parse` turns a message into nested Python lists whose atoms are
``str`` -- numbers stay text, the caller converts the ones it needs (so a
perception parser pays ``float()`` only for the values it reads).

Errors are one typed :class:`SExprError` carrying the byte ``offset`` of the
problem: a byte outside the alphabet (non-ASCII or a control byte), an
unbalanced ``)``, an unclosed ``(`` (typically a truncated packet) or an atom
at top level. Offsets are computed only on the error path, by a second scan,
so the common case pays nothing for them.

The writer (:func:`dumps`, :func:`effector`) refuses any atom the server
could split or misread (whitespace, parentheses, an empty string, NaN), so
what it produces always parses back to the same tree.
"""

from __future__ import annotations

import math
import numbers
import re

__all__ = ["SExprError", "Expr", "parse", "dumps", "effector", "format_float"]

#: A parsed expression: a list of atoms (str) and sub-expressions.
Expr = list


class SExprError(ValueError):
    """A message that is not a valid S-expression stream, or an unwritable value.

    ``reason`` says what is wrong; ``offset`` is the byte offset into the parsed
    input where it is (-1 for writer errors, which have no input).
    """

    def __init__(self, reason: str, offset: int = -1) -> None:
        self.reason = reason
        self.offset = offset
        super().__init__(f"{reason} at offset {offset}" if offset >= 0 else reason)


# Any character outside printable ASCII and the whitespace that separates tokens.
_INVALID_CHAR = re.compile(r"[^\x20-\x7e\t\n\r\f\v]")
# The tokens again, with positions, for the error path only.
_TOKEN = re.compile(r"[()]|[^\s()]+")
# What one written atom may be: printable ASCII without space or parentheses.
_WRITABLE_ATOM = re.compile(r"[!-'*-~]+")


def parse(data: bytes | bytearray | memoryview | str) -> list[Expr]:
    """The top-level expressions of ``data``, each a nested list of str atoms.

    ``b"(time (now 2.18))(GS (t 1.1))"`` gives
    ``[["time", ["now", "2.18"]], ["GS", ["t", "1.1"]]]``; empty (or blank)
    input gives ``[]``. Raises :class:`SExprError` with the offset of the
    first problem in the text.
    """
    if isinstance(data, str):
        text = data
    else:
        # latin-1 maps byte i to code point i, so character offsets are byte
        # offsets and a non-ASCII byte survives to be reported by the check below.
        text = bytes(data).decode("latin-1")
    bad = _INVALID_CHAR.search(text)
    if bad is not None:
        code = ord(bad.group())
        kind = "non-ASCII" if code > 0x7F else "control"
        raise SExprError(f"{kind} character 0x{code:02x}", bad.start())

    # Tokenize with C-level str methods rather than a regex: padding the
    # parentheses and splitting on whitespace is about 3x faster than
    # re.findall here, and is exact once the alphabet check above has passed
    # (str.split's whitespace within that alphabet is exactly " \t\n\r\f\v").
    top: list = []
    current = top
    stack: list[list] = []
    push = stack.append
    pop = stack.pop
    try:
        for token in text.replace("(", " ( ").replace(")", " ) ").split():
            if token == "(":
                child: list = []
                current.append(child)
                push(current)
                current = child
            elif token == ")":
                current = pop()
            else:
                current.append(token)
    except IndexError:  # pop from an empty stack: a ')' too many
        raise _locate_error(text) from None
    if stack:
        raise _locate_error(text)
    for expr in top:
        if expr.__class__ is str:
            raise _locate_error(text)
    return top


def _locate_error(text: str) -> SExprError:
    """The first structural error in ``text``, with its offset (slow path)."""
    open_offsets: list[int] = []
    for match in _TOKEN.finditer(text):
        token = match.group()
        if token == "(":
            open_offsets.append(match.start())
        elif token == ")":
            if not open_offsets:
                return SExprError("unbalanced ')'", match.start())
            open_offsets.pop()
        elif not open_offsets:
            return SExprError(f"atom {_preview(token)} at top level", match.start())
    if open_offsets:
        return SExprError(
            f"unbalanced '(' ({len(open_offsets)} still open at the end of the input;"
            " truncated?)",
            open_offsets[0],
        )
    raise AssertionError("parse reported an error that the scan does not find")  # pragma: no cover


def _preview(token: str, limit: int = 24) -> str:
    return repr(token if len(token) <= limit else token[:limit] + "...")


# --- writer -------------------------------------------------------------------


def format_float(x: float, digits: int = 4) -> str:
    """``x`` in fixed-point with at most ``digits`` decimals, trailing zeros dropped.

    Never uses exponent notation (the server's reader may not take it):
    ``-3.0 -> "-3"``, ``0.5 -> "0.5"``, ``1e-7 -> "0"``, ``-0.00001 -> "0"``.
    """
    if digits < 0:
        raise ValueError(f"digits must be >= 0, got {digits}")
    if not math.isfinite(x):
        raise SExprError(f"cannot write non-finite number {x!r}")
    text = f"{x:.{digits}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    if text == "-0":
        text = "0"
    return text


def _atom_text(atom: object, digits: int) -> str:
    if isinstance(atom, str):
        if _WRITABLE_ATOM.fullmatch(atom) is None:
            raise SExprError(f"unwritable atom {atom!r}: {_atom_problem(atom)}")
        return atom
    if isinstance(atom, bool):  # a bool is an int; "True" is surely a mistake
        raise SExprError(f"cannot write a bool atom ({atom!r})")
    if isinstance(atom, numbers.Integral):
        return str(int(atom))
    if isinstance(atom, numbers.Real):
        return format_float(float(atom), digits)
    raise SExprError(f"cannot write a {type(atom).__name__} atom ({atom!r})")


def _atom_problem(atom: str) -> str:
    if not atom:
        return "empty"
    for char in atom:
        if char.isspace():
            return "contains whitespace"
        if char in "()":
            return "contains a parenthesis"
        if not "!" <= char <= "~":
            return f"contains character 0x{ord(char):02x} (not printable ASCII)"
    return "invalid"  # pragma: no cover - the regex and this loop agree


def _write(expr: object, out: list[str], digits: int) -> None:
    if isinstance(expr, (list, tuple)):
        out.append("(")
        for i, item in enumerate(expr):
            if i:
                out.append(" ")
            _write(item, out, digits)
        out.append(")")
    else:
        out.append(_atom_text(expr, digits))


def dumps(expr: object, digits: int = 4) -> str:
    """The text of one expression: lists and tuples become ``( ... )``, atoms text.

    Atoms are ``str`` (printable ASCII without whitespace or parentheses),
    ``int`` or ``float`` (see :func:`format_float`, ``digits`` decimals).
    ``dumps(["beam", -3.0, 0.5, 90]) == "(beam -3 0.5 90)"``. Anything else
    raises :class:`SExprError`, so the result always parses back unchanged
    (up to the number formatting).
    """
    out: list[str] = []
    _write(expr, out, digits)
    return "".join(out)


def effector(name: str, *args: object, digits: int = 4) -> str:
    """One effector command: ``effector("beam", -3.0, 0.5, 90) == "(beam -3 0.5 90)"``.

    Arguments may be atoms or nested sequences (``effector("init", ["unum", 1])``).
    """
    return dumps([name, *args], digits)
