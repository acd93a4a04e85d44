"""Speed and false-accept rate of the team channel's codecs; prints one JSON object.

    python -m bench.channel_codec --json [--samples N] [--seed S]

For both codecs (``TeamCodec`` on the SimSpark field, ``CompactCodec`` on a
105 x 68 m field):

- ``encode_us`` / ``decode_us``: median over repeats of the mean time per
  message of a batch of varied valid messages (microseconds);
- ``false_accept``: of N seeded random inputs, how many decode to a
  TeamMessage, and a histogram of the rejection reasons. For the text codec
  two populations: random 20-character strings of the alphabet, and the same
  with our signature in bytes 1-2 (what reaches the checks past the
  signature); for the compact codec random 10-byte strings.
  ``stopped_by_check`` counts the ``bad_checksum`` rejections: the text codec
  checks last, so these passed every structural test and only the check
  stopped them (its own contribution); the compact codec checks its CRC
  first (the CRC carries the team signature).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from collections import Counter
from typing import Callable, Sequence

import numpy as np

from shared.field import SIMSPARK_FIELD
from shared.team_message import (
    ALPHABET,
    BASE,
    COMPACT_LENGTH,
    MESSAGE_LENGTH,
    CompactCodec,
    RejectReason,
    Rejection,
    Role,
    TeamCodec,
    TeamMessage,
)

_FIFA_FIELD = dataclasses.replace(SIMSPARK_FIELD, name="fifa_105x68", length=105.0, width=68.0)
_FORMATION = (Role.GOALIE, Role.DEFENDER, Role.DEFENDER, Role.DEFENDER, Role.MIDFIELDER, Role.MIDFIELDER,
              Role.SUPPORTER, Role.HERO, Role.FORWARD, Role.FORWARD, Role.SUPPORTER)  # fmt: skip


def _messages(codec, rng: np.random.Generator, n: int) -> list[TeamMessage]:
    """``n`` valid messages with positions spread over the codec's grid."""
    xs = rng.uniform(codec.x_axis.lo, codec.x_axis.hi, size=(n, 2))
    ys = rng.uniform(codec.y_axis.lo, codec.y_axis.hi, size=(n, 2))
    out = []
    for k in range(n):
        hero = int(rng.integers(1, 12))
        out.append(
            TeamMessage(
                sender=int(rng.integers(1, 12)),
                fallen=bool(rng.integers(2)),
                sees_ball=True,
                position_confident=bool(rng.integers(2)),
                ball=(float(xs[k, 0]), float(ys[k, 0])),
                position=(float(xs[k, 1]), float(ys[k, 1])),
                roles=_FORMATION,
                vote_hero=hero,
                vote_weight=float(rng.uniform()),
                slot_counter=k,
            )
        )
    return out


def _median_us(fn: Callable, items: Sequence, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for item in items:
            fn(item)
        times.append((time.perf_counter() - t0) / len(items))
    return statistics.median(times) * 1e6


def _false_accepts(decode: Callable, inputs: Sequence) -> dict:
    reasons: Counter = Counter()
    accepted = 0
    for item in inputs:
        result = decode(item)
        if isinstance(result, Rejection):
            reasons[str(result.reason)] += 1
        else:
            accepted += 1
    return {
        "samples": len(inputs),
        "accepted": accepted,
        "rate": accepted / len(inputs),
        "stopped_by_check": reasons.get(str(RejectReason.BAD_CHECKSUM), 0),
        "reasons": dict(sorted(reasons.items())),
    }


def run(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m bench.channel_codec", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--json", action="store_true", help="print the result as one JSON object (the default)"
    )
    parser.add_argument("--samples", type=int, default=100_000, help="random inputs per population")
    parser.add_argument("--seed", type=int, default=2013)
    parser.add_argument("--batch", type=int, default=1000, help="messages per timing batch")
    parser.add_argument("--repeats", type=int, default=15, help="timing batches (median taken)")
    args = parser.parse_args(argv)
    if args.samples < 1 or args.batch < 1 or args.repeats < 1:
        parser.error("--samples, --batch and --repeats must be >= 1")
    rng = np.random.default_rng(args.seed)

    text = TeamCodec(SIMSPARK_FIELD)
    compact = CompactCodec(_FIFA_FIELD)
    result: dict = {"seed": args.seed, "samples": args.samples}

    alphabet = np.array(list(ALPHABET))
    random_digits = rng.integers(0, BASE, size=(args.samples, MESSAGE_LENGTH))
    random_text = ["".join(row) for row in alphabet[random_digits]]
    signed_text = [text.signature + s[2:] for s in random_text]
    msgs = _messages(text, rng, args.batch)
    encoded = [text.encode(m) for m in msgs]
    result["text_codec"] = {
        "field": text.field.name,
        "quantization_error_m": list(text.quantization_error_m),
        "encode_us": _median_us(text.encode, msgs, args.repeats),
        "decode_us": _median_us(text.decode, encoded, args.repeats),
        "false_accept": {
            "random_alphabet": _false_accepts(text.decode, random_text),
            "random_with_our_signature": _false_accepts(text.decode, signed_text),
        },
    }

    random_octets = rng.integers(0, 256, size=(args.samples, COMPACT_LENGTH), dtype=np.uint8)
    random_bytes = [bytes(row) for row in random_octets]
    msgs = _messages(compact, rng, args.batch)
    encoded_b = [compact.encode(m) for m in msgs]
    result["compact_codec"] = {
        "field": compact.field.name,
        "quantization_error_m": list(compact.quantization_error_m),
        "encode_us": _median_us(compact.encode, msgs, args.repeats),
        "decode_us": _median_us(compact.decode, encoded_b, args.repeats),
        "false_accept": {"random_bytes": _false_accepts(compact.decode, random_bytes)},
    }
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    run()
