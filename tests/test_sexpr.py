"""shared.sexpr: the S-expression reader (structure, errors with offsets) and writer."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.sexpr import SExprError, dumps, effector, format_float, parse

FIXTURES = Path(__file__).parent / "fixtures" / "simspark"


def _first_see_raw() -> str:
    with open(FIXTURES / "static_poses.jsonl") as f:
        for line in f:
            record = json.loads(line)
            if record["has_see"]:
                return record["raw"]
    raise AssertionError("no See record in static_poses.jsonl")


# --- reading ------------------------------------------------------------------


def test_parse_top_level_expressions():
    assert parse(b"(time (now 2.18))(GS (t 1.1))") == [
        ["time", ["now", "2.18"]],
        ["GS", ["t", "1.1"]],
    ]


def test_parse_nesting_and_empty_lists():
    assert parse("(a (b (c (d))) () (e ()))") == [["a", ["b", ["c", ["d"]]], [], ["e", []]]]
    assert parse("()") == [[]]


def test_parse_deep_nesting():
    depth = 200
    tree = parse("(" * depth + "x" + ")" * depth)[0]
    for _ in range(depth - 1):
        assert len(tree) == 1
        tree = tree[0]
    assert tree == ["x"]


def test_parse_empty_and_blank_input():
    assert parse(b"") == []
    assert parse(" \t\r\n") == []


def test_parse_whitespace_is_only_a_separator():
    assert parse(b"  (a\tb\r\n(c\x0bd)\x0c)  ") == [["a", "b", ["c", "d"]]]
    assert parse(b"(a(b)c)") == [["a", ["b"], "c"]]


def test_parse_accepts_bytes_like_and_str_alike():
    text = "(See (G1R (pol 15.03 4.10 0.99)))"
    expected = [["See", ["G1R", ["pol", "15.03", "4.10", "0.99"]]]]
    for data in (text, text.encode(), bytearray(text.encode()), memoryview(text.encode())):
        assert parse(data) == expected


def test_parse_keeps_atoms_verbatim():
    # hear messages carry punctuation the server lets through (hear.jsonl)
    exprs = parse(rb"(hear Apollo3D 54.42 self A1s23_;\`|~*)(x -0.00 1e3 x" b'"y)')
    assert exprs == [["hear", "Apollo3D", "54.42", "self", "A1s23_;\\`|~*"], ["x", "-0.00", "1e3", 'x"y']]


def test_parse_real_perception():
    exprs = parse(_first_see_raw().encode())
    heads = [e[0] for e in exprs]
    assert heads[:6] == ["time", "GS", "GYR", "ACC", "HJ", "HJ"]
    see = exprs[heads.index("See")]
    assert ["G1R", ["pol", "15.03", "4.10", "0.99"]] in see


@pytest.mark.parametrize(
    "data, reason, offset",
    [
        (b"(a \xc3\xa9)", "non-ASCII character 0xc3", 3),
        ("(a \u00e9)", "non-ASCII character 0xe9", 3),
        (b"(a\x00b)", "control character 0x00", 2),
        (b"(a)\x1f", "control character 0x1f", 3),
        (b"(a))", "unbalanced ')'", 3),
        (b")", "unbalanced ')'", 0),
        (b"(a) ) (b", "unbalanced ')'", 4),
        (b"(a) (b (c)", "unbalanced '('", 4),
        (b"(", "unbalanced '('", 0),
        (b"(a) b", "atom 'b' at top level", 4),
        (b"x (a))", "atom 'x' at top level", 0),
    ],
)
def test_parse_errors_carry_reason_and_offset(data, reason, offset):
    with pytest.raises(SExprError) as info:
        parse(data)
    assert info.value.reason.startswith(reason)
    assert info.value.offset == offset
    assert str(info.value).endswith(f"at offset {offset}")
    assert isinstance(info.value, ValueError)


def test_parse_error_message_format():
    with pytest.raises(SExprError, match=r"^unbalanced '\)' at offset 3$"):
        parse(b"(a))")


def test_truncated_perception_points_at_the_open_expression():
    raw = _first_see_raw()
    cut = raw.index("(HJ (n raj3)") + 8  # inside the HJ expression
    with pytest.raises(SExprError) as info:
        parse(raw[:cut].encode())
    assert info.value.offset == raw.index("(HJ (n raj3)")
    assert "unbalanced '('" in info.value.reason


# --- writing ------------------------------------------------------------------


def test_effector_beam():
    assert effector("beam", -3.0, 0.5, 90) == "(beam -3 0.5 90)"


def test_effector_nested_and_no_arguments():
    assert effector("init", ["unum", 1], ["teamname", "Apollo3D"]) == "(init (unum 1) (teamname Apollo3D))"
    assert effector("syn") == "(syn)"


@pytest.mark.parametrize(
    "x, text",
    [
        (-3.0, "-3"),
        (0.5, "0.5"),
        (90.0, "90"),
        (1.23456, "1.2346"),
        (-0.00001, "0"),
        (1e-7, "0"),
        (1e20, "100000000000000000000"),
        (-12.5, "-12.5"),
    ],
)
def test_format_float_is_compact_fixed_point(x, text):
    assert format_float(x) == text


def test_format_float_digits():
    assert format_float(math.pi, digits=2) == "3.14"
    assert format_float(math.pi, digits=0) == "3"
    with pytest.raises(ValueError):
        format_float(1.0, digits=-1)


@pytest.mark.parametrize("x", [math.nan, math.inf, -math.inf])
def test_format_float_rejects_non_finite(x):
    with pytest.raises(SExprError, match="non-finite"):
        format_float(x)


def test_dumps_nested_lists_and_tuples():
    assert dumps(["a", ("b", 1, 2.25), [], ["c", ["d"]]]) == "(a (b 1 2.25) () (c (d)))"
    assert dumps("atom") == "atom"


@pytest.mark.parametrize(
    "atom, problem",
    [
        ("two words", "whitespace"),
        ("tab\there", "whitespace"),
        ("a(b", "parenthesis"),
        ("b)", "parenthesis"),
        ("", "empty"),
        ("\u00e9", "not printable ASCII"),
        ("a\x00", "not printable ASCII"),
    ],
)
def test_dumps_rejects_atoms_the_server_would_misparse(atom, problem):
    with pytest.raises(SExprError, match=problem):
        effector("say", atom)


@pytest.mark.parametrize("atom", [True, None, object(), b"bytes", math.nan])
def test_dumps_rejects_other_atom_types(atom):
    with pytest.raises(SExprError):
        dumps(["x", atom])


def test_dumps_accepts_numpy_numbers():
    np = pytest.importorskip("numpy")
    assert effector("he1", np.float64(0.25), np.int32(3)) == "(he1 0.25 3)"


# --- round trips --------------------------------------------------------------

# Atoms: printable ASCII without space or parentheses (what the server allows).
_ATOM_CHARS = "".join(chr(c) for c in range(0x21, 0x7F) if chr(c) not in "()")
atoms = st.text(alphabet=_ATOM_CHARS, min_size=1, max_size=8)
trees = st.recursive(
    st.lists(atoms, max_size=4),
    lambda children: st.lists(st.one_of(atoms, children), max_size=4),
    max_leaves=30,
)


@settings(max_examples=200, deadline=None)
@given(st.lists(trees, max_size=5))
def test_dumps_parse_round_trip(exprs):
    assert parse("".join(dumps(e) for e in exprs)) == exprs
    assert parse(" ".join(dumps(e) for e in exprs).encode()) == exprs


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_written_floats_read_back_within_the_last_digit(x):
    [[name, atom]] = parse(effector("he1", x))
    assert name == "he1"
    assert "e" not in atom.lower()
    assert abs(float(atom) - x) <= 0.5e-4 + 1e-9 * abs(x)


def test_real_perception_round_trips():
    exprs = parse(_first_see_raw())
    assert parse("".join(dumps(e) for e in exprs)) == exprs
