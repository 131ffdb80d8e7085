"""Interop of our signed MAVLink 2 TUNNEL frames with a real peer: pymavlink (pinned in
requirements.txt). Our frames must parse and verify in pymavlink with the right key and be
refused with a wrong one; frames pymavlink signed must verify in our carrier, and unsigned,
wrongly signed and replayed ones must be dropped and counted."""

import json
import os
import subprocess
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))
PAYLOAD_TYPE = 32800


def run_interop(interop_bin, *args):
    out = subprocess.run([str(interop_bin), *args], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def parse_with_pymavlink(data, key):
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
    messages, errors = [], 0
    for byte in data:
        try:
            message = mav.parse_char(bytes([byte]))
        except mavlink2.MAVError:
            errors += 1
            continue
        if message is not None and message.get_type() != "BAD_DATA":
            messages.append(message)
    return messages, errors, mav.signing


def pymavlink_frames(key, link_id=3, count=4, timestamp=None):
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        # 10 µs units since 2015-01-01, as the spec asks (pymavlink starts at 0 otherwise).
        mav.signing.timestamp = timestamp or int((time.time() - 1420070400) * 100000)
    frames, payloads = [], []
    for i in range(count):
        datagram = bytes([1, 1, 0, i, 0, 0, 0, 0]) + bytes([i] * (20 + i))
        padded = list(datagram) + [0] * (128 - len(datagram))
        msg = mav.tunnel_encode(0, 0, PAYLOAD_TYPE, len(datagram), padded)
        frames.append(msg.pack(mav))
        payloads.append(datagram.hex())
    return frames, payloads


def test_our_frames_verify_in_pymavlink(interop_bin, tmp_path):
    path = tmp_path / "ours.bin"
    written = run_interop(interop_bin, "write", KEY.hex(), str(path))
    messages, errors, signing = parse_with_pymavlink(path.read_bytes(), KEY)
    assert errors == 0
    assert len(messages) == len(written["datagrams"]) >= 2
    assert signing.goodsig_count == len(messages)
    assert signing.badsig_count == 0
    for message, expected in zip(messages, written["datagrams"]):
        assert message.get_type() == "TUNNEL"
        assert message.get_msgId() == 385
        assert message.payload_type == PAYLOAD_TYPE
        assert message.get_srcSystem() == 1 and message.get_srcComponent() == 191
        assert bytes(message.payload[: message.payload_length]).hex() == expected
        assert message.get_signed()


def test_our_frames_are_rejected_by_pymavlink_with_a_wrong_key(interop_bin, tmp_path):
    path = tmp_path / "ours.bin"
    written = run_interop(interop_bin, "write", KEY.hex(), str(path))
    messages, _errors, signing = parse_with_pymavlink(path.read_bytes(), WRONG_KEY)
    assert messages == []
    assert signing.badsig_count == len(written["datagrams"])
    assert signing.goodsig_count == 0


def test_pymavlink_signed_frames_verify_in_our_carrier(interop_bin, tmp_path):
    frames, payloads = pymavlink_frames(KEY)
    path = tmp_path / "theirs.bin"
    path.write_bytes(b"".join(frames))
    result = run_interop(interop_bin, "verify", KEY.hex(), str(path))
    assert result["received"] == len(frames)
    assert result["datagrams"] == payloads
    assert result["bad_signature"] == result["unsigned_rejected"] == result["replayed"] == 0


def test_our_carrier_rejects_wrong_key_unsigned_and_replayed_frames(interop_bin, tmp_path):
    signed, _ = pymavlink_frames(KEY)
    path = tmp_path / "wrong.bin"
    path.write_bytes(b"".join(signed))
    wrong = run_interop(interop_bin, "verify", WRONG_KEY.hex(), str(path))
    assert wrong["received"] == 0 and wrong["bad_signature"] == len(signed)
    assert wrong["datagrams"] == []

    unsigned, _ = pymavlink_frames(None)
    path.write_bytes(b"".join(unsigned))
    result = run_interop(interop_bin, "verify", KEY.hex(), str(path))
    assert result["received"] == 0 and result["unsigned_rejected"] == len(unsigned)

    # The same signed frame twice: the second is a replay. Garbage in between is skipped.
    path.write_bytes(signed[0] + b"\x00\xfd\x07garbage" + signed[0] + signed[1])
    result = run_interop(interop_bin, "verify", KEY.hex(), str(path))
    assert result["received"] == 2
    assert result["replayed"] == 1
