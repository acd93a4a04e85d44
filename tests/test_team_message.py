"""The team channel's codecs: layout, inverses on the grid, quantization error, rejections."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.field import SIMSPARK_FIELD
from shared.team_message import (
    ALPHABET,
    BASE,
    COMPACT_GRID_CELLS,
    COMPACT_LENGTH,
    GRID_CELLS,
    MESSAGE_LENGTH,
    SLOT_COUNTER_MODULUS,
    CompactCodec,
    EncodeError,
    GridAxis,
    RejectReason,
    Rejection,
    Role,
    TeamCodec,
    TeamMessage,
    counter_age,
    crc8,
)

FIFA_FIELD = dataclasses.replace(SIMSPARK_FIELD, name="fifa_test", length=105.0, width=68.0)
CODEC = TeamCodec(SIMSPARK_FIELD)
COMPACT = CompactCodec(FIFA_FIELD)

FORMATION = (
    Role.GOALIE,
    Role.DEFENDER,
    Role.DEFENDER,
    Role.MIDFIELDER,
    Role.MIDFIELDER,
    Role.SUPPORTER,
    Role.HERO,
    Role.FORWARD,
    Role.FORWARD,
    Role.SUPPORTER,
    Role.UNKNOWN,
)
SAMPLE = TeamMessage(
    sender=7,
    sees_ball=True,
    position_confident=True,
    ball=(1.234, -5.6),
    position=(-3.0, 2.0),
    roles=FORMATION,
    vote_hero=7,
    vote_weight=0.8,
    slot_counter=40,
)


def digits(text: str) -> list[int]:
    return [ALPHABET.index(c) for c in text]


def text_of(ds: list[int]) -> str:
    return "".join(ALPHABET[d] for d in ds)


def with_pair(text: str, byte: int, value: int) -> str:
    """``text`` with the two-digit field starting at 1-based ``byte`` set to ``value``."""
    ds = digits(text)
    ds[byte - 1], ds[byte] = divmod(value, BASE)
    return text_of(ds)


# --- strategies -------------------------------------------------------------------
def points(codec, beyond: float = 0.0):
    xs = st.floats(codec.x_axis.lo - beyond, codec.x_axis.hi + beyond, allow_nan=False)
    ys = st.floats(codec.y_axis.lo - beyond, codec.y_axis.hi + beyond, allow_nan=False)
    return st.one_of(st.none(), st.tuples(xs, ys))


@st.composite
def role_tuples(draw, players: int = 11):
    roles = draw(
        st.lists(
            st.sampled_from([Role.UNKNOWN, Role.DEFENDER, Role.MIDFIELDER, Role.FORWARD, Role.SUPPORTER]),
            min_size=players,
            max_size=players,
        )
    )
    slots = draw(st.permutations(range(players)))
    if draw(st.booleans()):
        roles[slots[0]] = Role.HERO
    if players > 1 and draw(st.booleans()):
        roles[slots[1]] = Role.GOALIE
    return tuple(roles)


@st.composite
def messages(draw, codec, beyond: float = 0.0):
    players = codec.players
    ball = draw(points(codec, beyond))
    position = draw(points(codec, beyond))
    hero = draw(st.one_of(st.none(), st.integers(1, players)))
    return TeamMessage(
        sender=draw(st.integers(1, players)),
        fallen=draw(st.booleans()),
        sees_ball=ball is not None and draw(st.booleans()),
        position_confident=position is not None and draw(st.booleans()),
        ball=ball,
        position=position,
        roles=draw(role_tuples(players)),
        vote_hero=hero,
        vote_weight=0.0 if hero is None else draw(st.floats(0.0, 1.0)),
        slot_counter=draw(st.integers(-(10**6), 10**6)),
    )


# --- alphabet and SimSpark say rules ------------------------------------------------
def test_alphabet_is_the_papers_83_characters():
    assert len(ALPHABET) == BASE == 83
    assert ALPHABET[0] == "*" and ALPHABET[-1] == "~"
    assert set(ALPHABET) == {chr(c) for c in range(0x2A, 0x7F)} - {";", "\\"}
    assert list(ALPHABET) == sorted(ALPHABET)


def test_alphabet_obeys_the_simspark_say_rules():
    allowed = {chr(c) for c in range(0x21, 0x7F)} - {"(", ")"}
    unsafe = {"'", '"', "\\", ";", " "}
    assert set(ALPHABET) <= allowed
    assert not set(ALPHABET) & unsafe


@given(messages(CODEC, beyond=5.0))
def test_encoded_message_is_a_valid_simspark_say(msg):
    text = CODEC.encode(msg)
    assert len(text) == MESSAGE_LENGTH == 20
    assert all(0x21 <= ord(c) <= 0x7E for c in text)
    assert not set(text) & set("() '\"\\;")


# --- layout --------------------------------------------------------------------------
def test_layout_byte_for_byte():
    text = CODEC.encode(SAMPLE)
    ds = digits(text)
    assert text[:2] == "A3"
    assert ds[2] == 7
    flags = (ds[3] * BASE + ds[4]) % 32
    assert flags == 0b11110  # not fallen, sees ball, ball valid, position valid, confident
    cell = lambda axis, v: axis.index(v)  # noqa: E731
    assert ds[5] * BASE + ds[6] == cell(CODEC.x_axis, 1.234)
    assert ds[7] * BASE + ds[8] == cell(CODEC.y_axis, -5.6)
    assert ds[9] * BASE + ds[10] == cell(CODEC.x_axis, -3.0)
    assert ds[11] * BASE + ds[12] == cell(CODEC.y_axis, 2.0)
    roles = 0
    for d in ds[13:18]:
        roles = roles * BASE + d
    assert roles == sum(int(r) * 7**k for k, r in enumerate(FORMATION))
    vote = ds[18] * BASE + ds[19]
    assert vote == (7 * 16 + 12) * 32 + 40 % 32  # hero 7, weight level floor(0.8 * 16), counter 40 mod 32


def test_known_encoding_does_not_drift():
    # A change here breaks every agent of an older build: bump the signature with it.
    assert CODEC.encode(SAMPLE) == "A31*jKD:/CnN5/nQ?4Zw"


def test_grid_spans_the_field_plus_margin():
    assert CODEC.margin_m == SIMSPARK_FIELD.margin
    assert (CODEC.x_axis.lo, CODEC.x_axis.hi) == (-17.0, 17.0)
    assert (CODEC.y_axis.lo, CODEC.y_axis.hi) == (-12.0, 12.0)
    assert CODEC.x_axis.cells == CODEC.y_axis.cells == GRID_CELLS == 5000
    ex, ey = CODEC.quantization_error_m
    assert ex == pytest.approx(34.0 / 5000 / 2)  # 3.4 mm
    assert ey == pytest.approx(24.0 / 5000 / 2)  # 2.4 mm


def test_grid_follows_the_field_model():
    codec = TeamCodec(FIFA_FIELD, margin_m=3.0)
    assert (codec.x_axis.lo, codec.x_axis.hi) == (-55.5, 55.5)
    assert (codec.y_axis.lo, codec.y_axis.hi) == (-37.0, 37.0)
    msg = dataclasses.replace(SAMPLE, ball=(50.0, -33.0))
    assert codec.decode(codec.encode(msg)).ball == pytest.approx((50.0, -33.0), abs=codec.x_axis.max_error)


# --- inverses and quantization -------------------------------------------------------
@given(messages(CODEC, beyond=5.0))
def test_decode_inverts_encode_on_the_grid(msg):
    assert CODEC.decode(CODEC.encode(msg)) == CODEC.quantize(msg)


@given(messages(TeamCodec(SIMSPARK_FIELD, players=7, signature="Zq")))
def test_inverse_holds_for_other_team_sizes(msg):
    codec = TeamCodec(SIMSPARK_FIELD, players=7, signature="Zq")
    assert codec.decode(codec.encode(msg)) == codec.quantize(msg)


def assert_exact_fields_survive(msg: TeamMessage, got: TeamMessage, roles=True) -> None:
    assert got.sender == msg.sender
    assert got.fallen == msg.fallen
    assert got.sees_ball == msg.sees_ball
    assert got.position_confident == msg.position_confident
    assert got.vote_hero == msg.vote_hero
    if roles:
        assert got.roles == tuple(msg.roles)
    assert got.slot_counter == msg.slot_counter % SLOT_COUNTER_MODULUS


@given(messages(CODEC))
def test_flags_sender_roles_and_vote_travel_exactly(msg):
    assert_exact_fields_survive(msg, CODEC.decode(CODEC.encode(msg)))


@given(messages(COMPACT))
def test_compact_flags_sender_own_role_and_vote_travel_exactly(msg):
    got = COMPACT.decode(COMPACT.encode(msg))
    assert_exact_fields_survive(msg, got, roles=False)
    assert got.roles[msg.sender - 1] == msg.roles[msg.sender - 1]


@given(messages(CODEC))
def test_quantization_error_is_at_most_half_a_cell(msg):
    q = CODEC.quantize(msg)
    ex, ey = CODEC.quantization_error_m
    for true, got in ((msg.ball, q.ball), (msg.position, q.position)):
        assert (true is None) == (got is None)
        if true is not None:
            assert abs(true[0] - got[0]) <= ex + 1e-9
            assert abs(true[1] - got[1]) <= ey + 1e-9
    if msg.vote_hero is not None:
        assert abs(q.vote_weight - msg.vote_weight) <= CODEC.weight_error + 1e-12
        assert 0.0 < q.vote_weight < 1.0
    assert q.slot_counter == msg.slot_counter % SLOT_COUNTER_MODULUS


@given(messages(CODEC, beyond=5.0))
def test_quantize_is_idempotent_and_encoding_is_canonical(msg):
    q = CODEC.quantize(msg)
    assert CODEC.quantize(q) == q
    assert CODEC.encode(q) == CODEC.encode(msg)


def test_positions_beyond_the_grid_are_clamped_to_its_edge():
    msg = dataclasses.replace(SAMPLE, ball=(100.0, -100.0), position=(-17.5, 12.0))
    q = CODEC.decode(CODEC.encode(msg))
    ex, ey = CODEC.quantization_error_m
    assert q.ball == pytest.approx((17.0 - ex, -12.0 + ey))
    assert q.position == pytest.approx((-17.0 + ex, 12.0 - ey))


def test_grid_axis_cells_and_centres():
    axis = GridAxis(-1.0, 1.0, 4)
    values = (-1.0, -0.51, -0.5, 0.0, 0.99, 1.0, 7.0, -7.0)
    assert [axis.index(v) for v in values] == [0, 0, 1, 2, 3, 3, 3, 0]
    assert [axis.centre(i) for i in range(4)] == [-0.75, -0.25, 0.25, 0.75]
    with pytest.raises(ValueError):
        GridAxis(1.0, 1.0, 4)


def test_counter_age_wraps():
    assert counter_age(30, 1) == 3
    assert counter_age(5, 5) == 0
    sent = CODEC.decode(CODEC.encode(dataclasses.replace(SAMPLE, slot_counter=1000))).slot_counter
    assert counter_age(sent, 1003) == 3


# --- values the codec cannot carry ----------------------------------------------------
@pytest.mark.parametrize(
    "change, words",
    [
        ({"sender": 0}, "sender"),
        ({"sender": 12}, "sender"),
        ({"sender": True}, "sender"),
        ({"sender": 3.0}, "sender"),
        ({"ball": (math.nan, 0.0)}, "finite"),
        ({"position": (0.0, math.inf)}, "finite"),
        ({"ball": (1.0, 2.0, 3.0)}, "ball"),
        ({"ball": None, "sees_ball": True}, "sees_ball"),
        ({"position": None, "position_confident": True}, "position_confident"),
        ({"roles": FORMATION[:10]}, "one entry per player"),
        ({"roles": (Role.HERO,) * 2 + FORMATION[2:]}, "HERO"),
        ({"roles": (Role.GOALIE,) * 11}, "GOALIE"),
        ({"roles": (7,) + FORMATION[1:]}, "not a Role"),
        ({"vote_hero": 0}, "None for no vote"),
        ({"vote_hero": 12}, "vote_hero"),
        ({"vote_hero": None, "vote_weight": 0.5}, "vote_weight must be 0"),
        ({"vote_weight": 1.5}, "[0, 1]"),
        ({"vote_weight": -0.1}, "[0, 1]"),
        ({"vote_weight": math.nan}, "[0, 1]"),
        ({"slot_counter": 2.5}, "slot_counter"),
    ],
)
@pytest.mark.parametrize("codec", [CODEC, COMPACT], ids=["text", "compact"])
def test_encode_refuses_what_it_cannot_carry(codec, change, words):
    with pytest.raises(EncodeError) as info:
        codec.encode(dataclasses.replace(SAMPLE, **change))
    assert words in str(info.value)
    with pytest.raises(EncodeError):
        codec.quantize(dataclasses.replace(SAMPLE, **change))


def test_bad_codec_configuration_is_refused():
    for kwargs in (
        {"signature": "A"},
        {"signature": "A;"},
        {"signature": "A("},
        {"players": 0},
        {"players": 12},
        {"margin_m": -1.0},
        {"margin_m": math.nan},
    ):
        with pytest.raises(ValueError):
            TeamCodec(SIMSPARK_FIELD, **kwargs)
    with pytest.raises(TypeError):
        TeamCodec("simspark")  # type: ignore[arg-type]


def test_decode_refuses_non_text():
    with pytest.raises(TypeError):
        CODEC.decode(b"A3" * 10)  # type: ignore[arg-type]


# --- rejections ---------------------------------------------------------------------------
VALID = CODEC.encode(SAMPLE)
NO_BALL = CODEC.encode(dataclasses.replace(SAMPLE, ball=None, sees_ball=False))
SEVEN = TeamCodec(SIMSPARK_FIELD, players=7)
SEVEN_VALID = SEVEN.encode(
    dataclasses.replace(SAMPLE, sender=3, roles=FORMATION[:7], vote_hero=None, vote_weight=0)
)


def flags_of(text: str) -> int:
    ds = digits(text)
    return (ds[3] * BASE + ds[4]) % 32


REJECTED = {
    RejectReason.WRONG_LENGTH: [VALID[:19], VALID + "*", ""],
    RejectReason.BAD_CHARACTER: [VALID[:5] + c + VALID[6:] for c in "() '\"\\;\x00é!#$%&"],
    RejectReason.WRONG_SIGNATURE: [
        "B3" + VALID[2:],
        TeamCodec(SIMSPARK_FIELD, signature="Op").encode(SAMPLE),  # the opponents' message
    ],
    RejectReason.BAD_SENDER: [VALID[:2] + ALPHABET[0] + VALID[3:], VALID[:2] + ALPHABET[12] + VALID[3:]],
    # sees the ball but no ball estimate: flags 0b11010 in the flags+check pair
    RejectReason.BAD_FLAGS: [
        with_pair(NO_BALL, 4, 0b00010),
        with_pair(VALID, 4, 0b10110),  # confident position but position not valid
    ],
    RejectReason.OUT_OF_RANGE: [with_pair(VALID, 6, GRID_CELLS), with_pair(VALID, 12, BASE * BASE - 1)],
    RejectReason.BAD_FILLER: [with_pair(NO_BALL, 8, 1)],
    RejectReason.BAD_ROLES: [
        VALID[:13] + "~~~~~" + VALID[18:],  # beyond 7**11
        VALID[:13] + text_of([0, 0, 0, 0, 8]) + VALID[18:],  # 8 = players 1 and 2 both HERO
        VALID[:13] + text_of([0, 0, 0, 0, 16]) + VALID[18:],  # 16 = players 1 and 2 both GOALIE
    ],
    RejectReason.BAD_VOTE: [
        with_pair(VALID, 19, 12 * 16 * 32),  # beyond the vote space
        with_pair(VALID, 19, (0 * 16 + 3) * 32),  # no hero but a weight
        (SEVEN, SEVEN_VALID[:18] + text_of(list(divmod((9 * 16 + 3) * 32, BASE)))),  # hero 9, team of 7
    ],
    RejectReason.BAD_CHECKSUM: [
        VALID[:19] + ALPHABET[(ALPHABET.index(VALID[19]) + 1) % BASE],  # counter + 1
        with_pair(VALID, 4, (ALPHABET.index(VALID[3]) * BASE + ALPHABET.index(VALID[4])) + 32),  # check + 1
    ],
}


def test_every_rejection_reason_is_covered():
    assert set(REJECTED) == set(RejectReason)


def rejected_cases():
    """pytest params (reason, codec, text) of REJECTED; an entry is a text or (codec, text)."""
    for reason, entries in REJECTED.items():
        for k, entry in enumerate(entries):
            codec, text = entry if isinstance(entry, tuple) else (CODEC, entry)
            yield pytest.param(reason, codec, text, id=f"{reason}-{k}")


@pytest.mark.parametrize("reason, codec, text", list(rejected_cases()))
def test_rejections_are_typed(reason, codec, text):
    result = codec.decode(text)
    assert isinstance(result, Rejection), result
    assert result.reason == reason, result
    assert result.detail


def test_flag_combinations_need_their_estimates():
    assert flags_of(NO_BALL) == 0b11000
    assert isinstance(CODEC.decode(NO_BALL), TeamMessage)


def test_every_single_character_change_outside_the_flags_is_rejected():
    ds = digits(VALID)
    for i in (0, 1, 2, *range(5, 20)):
        for d in range(BASE):
            if d != ds[i]:
                changed = ds.copy()
                changed[i] = d
                assert isinstance(CODEC.decode(text_of(changed)), Rejection), (i, d)


def test_every_swap_of_two_different_characters_outside_the_flags_is_rejected():
    ds = digits(VALID)
    positions = (0, 1, 2, *range(5, 20))
    for a in positions:
        for b in positions:
            if a < b and ds[a] != ds[b]:
                swapped = ds.copy()
                swapped[a], swapped[b] = ds[b], ds[a]
                assert isinstance(CODEC.decode(text_of(swapped)), Rejection), (a, b)


@settings(max_examples=300)
@given(st.text(alphabet=ALPHABET, min_size=20, max_size=20))
def test_random_alphabet_strings_never_raise_and_accepted_ones_are_canonical(text):
    result = CODEC.decode(text)
    assert isinstance(result, (TeamMessage, Rejection))
    if isinstance(result, TeamMessage):
        assert CODEC.encode(result) == text


@given(st.text(max_size=40))
def test_any_text_never_raises(text):
    assert isinstance(CODEC.decode(text), (TeamMessage, Rejection))


def test_random_strings_with_our_signature_are_almost_always_rejected():
    """About 5e-6 of such strings pass (module docstring); without the check about 1e-3 would."""
    rng = np.random.default_rng(20130101)
    n = 20_000
    body = rng.integers(0, BASE, size=(n, MESSAGE_LENGTH - 2))
    alphabet = np.array(list(ALPHABET))
    accepted = 0
    reached_check = 0
    for row in alphabet[body]:
        result = CODEC.decode("A3" + "".join(row))
        accepted += isinstance(result, TeamMessage)
        reached_check += isinstance(result, Rejection) and result.reason == RejectReason.BAD_CHECKSUM
    assert accepted <= 2
    assert reached_check >= 5  # the structural checks alone would let these through


# --- compact profile ------------------------------------------------------------------------
def test_crc8_autosar_check_value():
    assert crc8(b"123456789") == 0xDF
    assert crc8(b"") == 0x00


def test_compact_grid_resolution():
    assert COMPACT.x_axis.cells == COMPACT_GRID_CELLS == 4096
    ex, ey = COMPACT.quantization_error_m
    assert ex == pytest.approx(109.0 / 4096 / 2)  # 1.33 cm
    assert ey == pytest.approx(72.0 / 4096 / 2)  # 0.88 cm


@given(messages(COMPACT, beyond=5.0))
def test_compact_decode_inverts_encode(msg):
    data = COMPACT.encode(msg)
    assert isinstance(data, bytes) and len(data) == COMPACT_LENGTH <= 10
    assert COMPACT.decode(data) == COMPACT.quantize(msg)
    assert COMPACT.encode(COMPACT.decode(data)) == data


@given(messages(COMPACT))
def test_compact_quantization_error(msg):
    q = COMPACT.quantize(msg)
    ex, ey = COMPACT.quantization_error_m
    for true, got in ((msg.ball, q.ball), (msg.position, q.position)):
        assert (true is None) == (got is None)
        if true is not None:
            assert abs(true[0] - got[0]) <= ex + 1e-9
            assert abs(true[1] - got[1]) <= ey + 1e-9
    if msg.vote_hero is not None:
        assert abs(q.vote_weight - msg.vote_weight) <= COMPACT.weight_error + 1e-12


def test_compact_carries_only_the_senders_own_role():
    q = COMPACT.decode(COMPACT.encode(SAMPLE))
    assert q.roles[6] == Role.HERO
    assert all(r == Role.UNKNOWN for k, r in enumerate(q.roles) if k != 6)


def compact_payload(
    sender=7, flags=0b11110, bx=100, by=200, ox=300, oy=400, role=1, hero=7, weight=3, counter=5,
    signature=b"A3",
) -> bytes:
    """A compact message built field by field (the layout of the CompactCodec docstring), CRC sealed."""
    word = sender
    fields = (
        (flags, 5), (bx, 12), (by, 12), (ox, 12), (oy, 12), (role, 3), (hero, 4), (weight, 3), (counter, 5),
    )  # fmt: skip
    for value, bits in fields:
        word = (word << bits) | value
    payload = word.to_bytes(9, "big")
    return payload + bytes((crc8(signature + payload),))


COMPACT_REJECTED = {
    RejectReason.WRONG_LENGTH: [b"", b"\x00" * 9, compact_payload() + b"\x00"],
    RejectReason.BAD_CHECKSUM: [
        compact_payload(signature=b"XY"),
        CompactCodec(FIFA_FIELD, signature="Op").encode(SAMPLE),  # the opponents' message
    ],
    RejectReason.BAD_SENDER: [compact_payload(sender=s) for s in (0, 12, 15)],
    RejectReason.BAD_FLAGS: [
        compact_payload(flags=0b00010, bx=0, by=0),  # sees the ball, no ball estimate
        compact_payload(flags=0b10110, ox=0, oy=0),  # confident position, no position
    ],
    RejectReason.BAD_FILLER: [
        compact_payload(flags=0b11000, bx=5, by=0),
        compact_payload(flags=0b00110, ox=0, oy=1),
    ],
    RejectReason.BAD_ROLES: [compact_payload(role=7)],
    RejectReason.BAD_VOTE: [compact_payload(hero=12), compact_payload(hero=0, weight=2)],
}


def test_compact_sample_payload_is_valid():
    assert isinstance(COMPACT.decode(compact_payload()), TeamMessage)


@pytest.mark.parametrize(
    "reason, data",
    [pytest.param(r, d, id=f"{r}-{k}") for r, ds in COMPACT_REJECTED.items() for k, d in enumerate(ds)],
)
def test_compact_rejections_are_typed(reason, data):
    result = COMPACT.decode(data)
    assert isinstance(result, Rejection), result
    assert result.reason == reason, result


def test_compact_detects_every_one_and_two_bit_error():
    word = int.from_bytes(COMPACT.encode(SAMPLE), "big")
    n = 8 * COMPACT_LENGTH
    for errors in [1 << a for a in range(n)] + [(1 << a) | (1 << b) for a in range(n) for b in range(a)]:
        result = COMPACT.decode((word ^ errors).to_bytes(COMPACT_LENGTH, "big"))
        assert isinstance(result, Rejection) and result.reason == RejectReason.BAD_CHECKSUM, bin(errors)


@given(st.binary(max_size=16))
def test_compact_random_bytes_never_raise(data):
    result = COMPACT.decode(data)
    assert isinstance(result, (TeamMessage, Rejection))
    if isinstance(result, TeamMessage):
        assert COMPACT.encode(result) == data


def test_compact_decode_refuses_text():
    with pytest.raises(TypeError):
        COMPACT.decode("A3" * 5)  # type: ignore[arg-type]
