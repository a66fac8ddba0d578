"""Hand-made HTTP/2 (RFC 9113) frames, HPACK (RFC 7541) header fields and gRPC
message framing: just enough for tests/test_faults.py to send gRPC requests on a raw
socket and then stop reading it (grpcio's transport keeps reading and growing its
windows whatever the application does). No Huffman coding, no dynamic table, one-byte
HPACK lengths: not a general HTTP/2 client."""

from __future__ import annotations

# What a client sends first (RFC 9113 §3.4), before its SETTINGS frame.
H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
# Frame types (RFC 9113 §6).
DATA, HEADERS, RST_STREAM, SETTINGS, PING, GOAWAY, WINDOW_UPDATE = 0, 1, 3, 4, 6, 7, 8
# Flags: END_STREAM on DATA and HEADERS, ACK on SETTINGS and PING, END_HEADERS on HEADERS.
END_STREAM, ACK, END_HEADERS = 0x1, 0x1, 0x4
FRAME_HEADER_BYTES = 9
# HPACK static table entries (RFC 7541 Appendix A).
METHOD_POST, SCHEME_HTTP = 3, 6


def h2_frame(kind: int, flags: int, stream: int, payload: bytes = b"") -> bytes:
    """One frame: a 24-bit payload length, the type, the flags, the reserved bit (0)
    and a 31-bit stream id, all big-endian; then the payload."""
    assert 0 <= stream < 1 << 31, f"stream id {stream} does not fit in 31 bits"
    header = len(payload).to_bytes(3, "big") + bytes([kind, flags])
    return header + stream.to_bytes(4, "big") + payload


def parse_frame_header(data: bytes) -> tuple[int, int, int, int]:
    """(payload length, type, flags, stream id) from the first 9 bytes of `data`; the
    reserved bit is dropped."""
    assert len(data) >= FRAME_HEADER_BYTES, f"{len(data)} bytes are not a frame header"
    size = int.from_bytes(data[:3], "big")
    return size, data[3], data[4], int.from_bytes(data[5:9], "big") & 0x7FFFFFFF


def hpack_indexed(index: int) -> bytes:
    """A header field from the HPACK static table, by its index (under 127)."""
    assert 0 < index < 127, "one-byte HPACK indices only"
    return bytes([0x80 | index])


def hpack_literal(name: str, value: str) -> bytes:
    """A header as an HPACK literal without indexing, new name, no Huffman coding."""

    def string(text: str) -> bytes:
        raw = text.encode()
        assert len(raw) < 127, "one-byte HPACK lengths only"
        return bytes([len(raw)]) + raw

    return b"\x00" + string(name) + string(value)


def grpc_message(message: bytes) -> bytes:
    """A gRPC length-prefixed message, uncompressed: flag 0, a 32-bit length, the bytes."""
    return b"\x00" + len(message).to_bytes(4, "big") + message


def grpc_messages(data: bytes) -> list[bytes]:
    """The messages of a run of whole gRPC length-prefixed messages."""
    out = []
    while data:
        size = int.from_bytes(data[1:5], "big")
        out.append(data[5 : 5 + size])
        data = data[5 + size :]
    return out
