"""tests/http2_frames.py on its own (no server): the encoders against bytes worked out
by hand from RFC 9113 (HTTP/2) and RFC 7541 (HPACK), and the decoders against them."""

from __future__ import annotations

import pytest

from http2_frames import (
    ACK,
    DATA,
    END_HEADERS,
    END_STREAM,
    H2_PREFACE,
    HEADERS,
    METHOD_POST,
    SCHEME_HTTP,
    SETTINGS,
    WINDOW_UPDATE,
    grpc_message,
    grpc_messages,
    h2_frame,
    hpack_indexed,
    hpack_literal,
    parse_frame_header,
)


def test_the_preface_is_the_one_in_rfc_9113():
    # RFC 9113 §3.4: 0x505249202a20485454502f322e300d0a0d0a534d0d0a0d0a
    assert H2_PREFACE == bytes.fromhex("505249202a20485454502f322e300d0a0d0a534d0d0a0d0a")


def test_frame_headers_are_length_type_flags_and_stream_id():
    # An empty SETTINGS ack on stream 0: length 0, type 4, flags 0x1, stream 0.
    assert h2_frame(SETTINGS, ACK, 0) == bytes.fromhex("000000 04 01 00000000")
    # DATA, END_STREAM, stream 3, 2 bytes of payload.
    assert h2_frame(DATA, END_STREAM, 3, b"hi") == (bytes.fromhex("000002 00 01 00000003") + b"hi")
    # HEADERS with END_HEADERS on stream 1.
    assert h2_frame(HEADERS, END_HEADERS, 1, b"\x83")[:9] == bytes.fromhex("000001 01 04 00000001")
    # A 66 051-byte (0x010203) payload on the highest stream id, 2^31 - 1.
    frame = h2_frame(WINDOW_UPDATE, 0, 0x7FFFFFFF, bytes(0x010203))
    assert frame[:9] == bytes.fromhex("010203 08 00 7fffffff")
    assert len(frame) == 9 + 0x010203


def test_a_stream_id_over_31_bits_is_refused():
    with pytest.raises(AssertionError):
        h2_frame(DATA, 0, 1 << 31)


def test_frame_headers_parse_back_without_the_reserved_bit():
    # Length 5, HEADERS, END_HEADERS, stream 7 with the reserved bit set; then more bytes.
    assert parse_frame_header(bytes.fromhex("000005 01 04 80000007") + b"xyz") == (
        5,
        HEADERS,
        END_HEADERS,
        7,
    )
    for kind, flags, stream, payload in [
        (DATA, END_STREAM, 9, b"abc"),
        (SETTINGS, 0, 0, b""),
    ]:
        frame = h2_frame(kind, flags, stream, payload)
        assert parse_frame_header(frame) == (len(payload), kind, flags, stream)
    with pytest.raises(AssertionError):
        parse_frame_header(b"\x00" * 8)


def test_an_hpack_literal_without_indexing_with_a_new_name():
    # RFC 7541 C.2.1 encodes custom-key: custom-header with incremental indexing
    # (first byte 0x40); without indexing (§6.2.2) the first byte is 0x00 instead.
    assert hpack_literal("custom-key", "custom-header") == bytes.fromhex("00 0a 637573746f6d2d6b6579 0d 637573746f6d2d686561646572")
    assert hpack_literal("te", "trailers") == b"\x00\x02te\x08trailers"


def test_hpack_string_lengths_stay_within_one_byte():
    # 126 fits the 7-bit prefix; 127 would need a continuation byte (RFC 7541 §5.1).
    assert hpack_literal("x" * 126, "")[:2] == b"\x00\x7e"
    with pytest.raises(AssertionError, match="one-byte"):
        hpack_literal("x" * 127, "")


def test_hpack_indexed_fields_are_the_static_table_index_with_the_top_bit():
    # RFC 7541 C.3.1: :method GET, :scheme http, :path / is 82 86 84.
    assert hpack_indexed(2) + hpack_indexed(6) + hpack_indexed(4) == b"\x82\x86\x84"
    # :method POST (index 3), :scheme http (index 6).
    assert hpack_indexed(METHOD_POST) + hpack_indexed(SCHEME_HTTP) == b"\x83\x86"
    with pytest.raises(AssertionError):
        hpack_indexed(127)


def test_grpc_messages_are_a_zero_flag_and_a_32_bit_length():
    assert grpc_message(b"\x0a\x03j-1") == b"\x00\x00\x00\x00\x05\x0a\x03j-1"
    assert grpc_message(b"") == b"\x00\x00\x00\x00\x00"
    messages = [b"one", b"", bytes(300)]
    assert grpc_messages(b"".join(grpc_message(m) for m in messages)) == messages
    assert grpc_messages(b"") == []
