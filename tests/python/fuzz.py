"""A seeded mutator for fuzzing decoders from real captured messages (issue 16): bit flips, bytes
and words set to interesting values (including the bit patterns of NaN and infinity), ranges
erased, inserted and duplicated, truncation, splices between two messages, and varints (protobuf
tags, lengths and integers) overwritten with huge values. Most cases keep the message's structure,
to get past the decoder to the checks behind it: a protobuf field, or a JSON value, is changed
with the lengths kept right.

Case `i` of a run depends only on the run's seed and `i`, so a failure names the one case that
reproduces it. RENDASUNDER_FUZZ_SEED changes the seed (default FUZZ_SEED), and
RENDASUNDER_FUZZ_ITERATIONS the number of cases each target runs (bench/fuzz.py sets it large)."""
from __future__ import annotations

import json
import os
import random
import struct
from collections.abc import Iterator, Sequence

FUZZ_SEED = 16  # the number: any fixed value keeps `make test` repeatable
STRUCTURED = 0.7  # the share of cases that keep the wire format (protobuf or JSON)

BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFF)
WORDS = (
    struct.pack("<f", float("nan")), struct.pack("<f", float("inf")), struct.pack("<f", -float("inf")),
    struct.pack("<f", 3.4e38), struct.pack("<f", -3.4e38), struct.pack("<f", 1e-45), struct.pack("<f", -0.0),
    struct.pack("<d", float("nan")), struct.pack("<d", float("inf")), struct.pack("<d", -1e308),
    struct.pack("<d", 5e-324), struct.pack("<i", -1), struct.pack("<i", 2**31 - 1),
    struct.pack("<i", -2**31), struct.pack("<q", 2**63 - 1), struct.pack("<q", -2**63),
    b"\xff\xff", b"\x00\x80",
)
VARINTS = (0, 1, 127, 128, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**53 + 1, 2**63 - 1, 2**63,
           2**64 - 2**31, 2**64 - 1)  # the last two: int32's least and -1, as protobuf encodes them
JSON_VALUES = (0, -1, 1, 2**31, 2**63, 10**400, 1e308, -1e308, 5e-324, -0.0, float("nan"),
               float("inf"), -float("inf"), "", "x" * 5000, "../..", "\u0000", "\ud800", None, True,
               [], {}, [[[[[[[[[[]]]]]]]]]])


def seed() -> int:
    return int(os.environ.get("RENDASUNDER_FUZZ_SEED", FUZZ_SEED))


def iterations(default: int) -> int:
    """The cases a target runs: `default` (a few seconds' worth), or RENDASUNDER_FUZZ_ITERATIONS."""
    return int(os.environ.get("RENDASUNDER_FUZZ_ITERATIONS", default))


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        low, n = n & 0x7F, n >> 7
        out.append(low | (0x80 if n else 0))
        if not n:
            return bytes(out)


class Mutator:
    """Mutants of a corpus of real messages: `mutant(i)` is case i, from the corpus and the seed
    alone; at most `max_size` bytes."""

    def __init__(self, corpus: Sequence[bytes], seed: int, max_size: int = 1 << 16,
                 structure: str = "protobuf"):
        """`structure`: what the messages are, "protobuf", "json" or "bytes" (raw bytes only)."""
        if not corpus:
            raise ValueError("a mutator needs at least one captured message")
        self.corpus, self.seed, self.max_size = list(corpus), seed, max_size
        self.structured = {"protobuf": Mutator._field, "json": Mutator._json_value, "bytes": None}[structure]

    def mutant(self, i: int) -> tuple[int, bytes]:
        """(index of the corpus message it came from, the mutant)."""
        original = self._rng(i).randrange(len(self.corpus))
        return original, self.mutate(self.corpus[original], i)

    def mutate(self, message: bytes, i: int) -> bytes:
        """Case i's mutations applied to `message` (splices still draw from the corpus): for a
        message the caller adapts first, e.g. a captured reply readdressed to a new request."""
        rng = self._rng(i)
        data = bytearray(message)
        # Most cases keep the wire format, to reach the checks behind the decoder; the rest
        # are raw bytes for the decoder itself.
        ops = (self.structured,) if self.structured and rng.random() < STRUCTURED else self.BYTE_OPS
        for _ in range(rng.choice((1, 1, 1, 2, 2, 3, 4, 8))):
            rng.choice(ops)(self, rng, data)
            if len(data) > self.max_size:
                break
        return bytes(data[:self.max_size])

    def _repeats(self, rng, size: int, choices) -> int:
        """How many copies of a piece of `size` bytes: one of `choices`, within about max_size."""
        return min(rng.choice(choices), max(1, self.max_size // max(1, size)))

    def _rng(self, i: int) -> random.Random:
        return random.Random(self.seed * 1_000_003 + i)

    def cases(self, n: int) -> Iterator[tuple[int, int, bytes]]:
        """(case, corpus index, mutant) for the cases 0..n-1."""
        for i in range(n):
            yield (i, *self.mutant(i))

    def describe(self, i: int, note: str = "", data: bytes | None = None) -> str:
        """What a failure report says: how to run the case again, and its bytes (`data`: those
        that mutate() made, else mutant(i)'s)."""
        source = "an adapted message" if data is not None else f"captured message {self.mutant(i)[0]}"
        data = self.mutant(i)[1] if data is None else data
        shown = data[:96].hex() + ("..." if len(data) > 96 else "")
        return f"RENDASUNDER_FUZZ_SEED={self.seed} case {i}: {note} ({len(data)} bytes from {source}: {shown})"

    # -- the mutations, each in place -----------------------------------------------------------

    @staticmethod
    def _at(rng: random.Random, data: bytearray, end: bool = False) -> int:
        return rng.randrange(len(data) + (1 if end else 0)) if data or end else 0

    def _flip_bit(self, rng, data):
        if data:
            data[self._at(rng, data)] ^= 1 << rng.randrange(8)

    def _set_byte(self, rng, data):
        if data:
            data[self._at(rng, data)] = rng.choice(BYTES + (rng.randrange(256),))

    def _set_word(self, rng, data):
        word = rng.choice(WORDS)
        at = self._at(rng, data, end=True)
        data[at:at + len(word)] = word

    def _erase(self, rng, data):
        if data:
            at = self._at(rng, data)
            del data[at:at + rng.randint(1, max(1, len(data) // 4))]

    def _insert(self, rng, data):
        at = self._at(rng, data, end=True)
        data[at:at] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 32)))

    def _duplicate(self, rng, data):
        if data:
            at = self._at(rng, data)
            piece = data[at:at + rng.randint(1, 64)]
            data[at:at] = piece * rng.choice((1, 2, 16, 256))

    def _truncate(self, rng, data):
        del data[self._at(rng, data, end=True):]

    def _splice(self, rng, data):
        other = rng.choice(self.corpus)
        cut, other_cut = self._at(rng, data, end=True), rng.randrange(len(other) + 1)
        data[cut:] = other[other_cut:]

    def _varint(self, rng, data):
        """A varint rewritten in place: the one starting at a random byte (a tag, a length or an
        integer where it lands on one) becomes a huge or boundary value."""
        at = self._at(rng, data, end=True)
        end = at
        while end < len(data) and data[end] & 0x80:
            end += 1
        data[at:min(end + 1, len(data))] = varint(rng.choice(VARINTS))

    def _field(self, rng, data):
        """A protobuf field changed in place, its lengths kept right so the message still parses:
        found by walking the wire format (into a length-delimited field that parses as a message,
        most of the time), then given a boundary value for its wire type, repeated, dropped,
        renumbered, or its bytes mutated."""
        fields = wire_fields(data)
        if not fields:
            return self._varint(rng, data)
        start, key_end, tag, kind, value_start, end = rng.choice(fields)
        if kind == 2 and wire_fields(data[value_start:end]) and rng.random() < 0.7:
            inner = bytearray(data[value_start:end])
            self._field(rng, inner)
            data[start:end] = data[start:key_end] + varint(len(inner)) + inner
            return
        action = rng.randrange(5)
        if action == 0:    # a boundary value for its type
            value = {0: varint(rng.choice(VARINTS)), 1: rng.choice([w for w in WORDS if len(w) == 8]),
                     5: rng.choice([w for w in WORDS if len(w) == 4])}.get(kind)
            if value is None:  # length-delimited: its bytes mutated, its length fixed up
                inner = bytearray(data[value_start:end])
                rng.choice(self.BYTE_OPS[:7])(self, rng, inner)
                value = varint(len(inner)) + inner
            data[key_end:end] = value
        elif action == 1:  # repeated, or sent again (the last one wins)
            data[end:end] = data[start:end] * self._repeats(rng, end - start, (1, 2, 100, 4000))
        elif action == 2:
            del data[start:end]
        elif action == 3:  # another field number, known or not
            data[start:key_end] = varint((rng.choice((1, 2, 3, 4, 7, 15, 16, 536870911)) << 3) | kind)
        elif end > value_start:
            data[rng.randrange(value_start, end)] ^= 1 << rng.randrange(8)

    def _json_value(self, rng, data):
        """A value somewhere in a JSON document replaced by an extreme one (a huge integer, NaN, a
        lone surrogate, a long string, another type), repeated in its list, or its key dropped or
        renamed; the document is written again."""
        try:
            doc = json.loads(data)
        except (ValueError, RecursionError):
            return self._flip_bit(rng, data)
        slots = []  # (container, key) for every value inside the document
        def walk(node):
            items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
            for key, value in items:
                slots.append((node, key))
                walk(value)
        walk(doc)
        if not slots:
            doc = rng.choice(JSON_VALUES)
        else:
            node, key = rng.choice(slots)
            action = rng.randrange(4)
            if action == 0 or (action == 1 and not isinstance(node, list)):
                node[key] = rng.choice(JSON_VALUES)
            elif action == 1:
                size = len(json.dumps(node[key], allow_nan=True)) + 2
                node[key:key + 1] = [node[key]] * self._repeats(rng, size, (2, 100, 20000))
            elif action == 2:
                del node[key]
            elif isinstance(node, dict):
                node[rng.choice(("", "x", key + key, key.upper()))] = node.pop(key)
            else:
                node[key] = [node[key]]
        data[:] = json.dumps(doc, allow_nan=True).encode()

    BYTE_OPS = (_flip_bit, _set_byte, _set_word, _erase, _insert, _duplicate, _truncate, _splice,
                _varint)


def wire_fields(data) -> list[tuple[int, int, int, int, int, int]] | None:
    """The top-level fields of a protobuf message as (start, key end, field number, wire type,
    value start, end), or None where `data` is not the wire format."""
    fields, at, n = [], 0, len(data)
    def read_varint(i):
        value, shift = 0, 0
        while i < n and shift < 70:
            b = data[i]
            value |= (b & 0x7F) << shift
            i, shift = i + 1, shift + 7
            if not b & 0x80:
                return value, i
        raise ValueError
    try:
        while at < n:
            key, key_end = read_varint(at)
            tag, kind = key >> 3, key & 7
            if tag == 0:
                return None
            if kind == 0:
                _, end = read_varint(key_end)
                value_start = key_end
            elif kind in (1, 5):
                value_start, end = key_end, key_end + (8 if kind == 1 else 4)
            elif kind == 2:
                length, value_start = read_varint(key_end)
                end = value_start + length
            else:
                return None
            if end > n:
                return None
            fields.append((at, key_end, tag, kind, value_start, end))
            at = end
    except ValueError:
        return None
    return fields
