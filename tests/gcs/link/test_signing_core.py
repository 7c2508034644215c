"""MAVLink 2 signing core: key derivation, pymavlink-compatible signatures, replay rules."""

from __future__ import annotations

import hashlib

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import signing
from gcs.link.signing import SignatureVerifier

NOW = 1_765_000_000.0  # a Unix time in 2025
KEY = signing.key_from_passphrase("correct-horse")
OTHER = signing.key_from_passphrase("battery-staple")


def _signer(key: bytes, *, sysid: int = 1, link_id: int = 0, now: float = NOW) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    signing.configure_outgoing(mav, key, link_id=link_id, now_unix_s=now)
    return mav


def _frame(mav: mavlink2.MAVLink) -> bytes:
    return bytes(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))


def test_key_matches_mavproxy_derivation() -> None:
    assert KEY == hashlib.sha256(b"correct-horse").digest()
    assert len(KEY) == signing.KEY_LEN


@pytest.mark.parametrize("bad", ["", "two words", "caf\u00e9", "tab\there"])
def test_bad_passphrases_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="passphrase"):
        signing.key_from_passphrase(bad)


def test_key_file_and_environment(tmp_path) -> None:
    f = tmp_path / "key"
    f.write_text("correct-horse\n")
    assert signing.read_key_file(f) == KEY
    assert signing.key_from_environment(environ={}) is None
    assert signing.key_from_environment(environ={signing.ENV_KEY: "correct-horse"}) == KEY
    assert signing.key_from_environment(environ={signing.ENV_KEY_FILE: str(f)}) == KEY
    assert signing.key_from_environment(f, environ={signing.ENV_KEY: "x"}) == KEY
    with pytest.raises(ValueError, match="cannot read"):
        signing.read_key_file(tmp_path / "missing")
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ValueError, match="empty"):
        signing.read_key_file(tmp_path / "empty")


def test_timestamp_units() -> None:
    assert signing.signing_timestamp(signing.SIGNING_EPOCH_UNIX_S + 1.0) == 100_000
    assert signing.signing_timestamp(0.0) == 0


def test_pymavlink_signed_frames_verify_and_pymavlink_accepts_ours() -> None:
    ver = SignatureVerifier(KEY)
    tx = _signer(KEY)
    frames = [_frame(tx) for _ in range(5)]
    assert all(signing.is_signed(f) for f in frames)
    assert [ver.check(f, NOW) for f in frames] == ["ok"] * 5
    rx = mavlink2.MAVLink(None)
    rx.signing.secret_key = KEY
    msgs = rx.parse_buffer(b"".join(frames))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 5


def test_unsigned_wrong_key_replay_and_stale() -> None:
    ver = SignatureVerifier(KEY)
    unsigned = bytes(
        mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
            mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        )
    )
    v1 = bytes(
        mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
            mavlink2.MAVLink(None, srcSystem=1, srcComponent=1), force_mavlink1=True
        )
    )
    assert ver.check(unsigned, NOW) == "unsigned"
    assert ver.check(v1, NOW) == "unsigned"
    assert ver.check(_frame(_signer(OTHER)), NOW) == "bad_signature"
    good = _frame(_signer(KEY))
    assert ver.check(good, NOW) == "ok"
    assert ver.check(good, NOW + 1.0) == "replay"
    # a new stream (other sysid) two minutes behind the receiver's clock
    old = _frame(_signer(KEY, sysid=7, now=NOW - 120.0))
    assert ver.check(old, NOW) == "stale_timestamp"
    # a flipped signature bit
    bad = bytearray(_frame(_signer(KEY, sysid=8)))
    bad[-1] ^= 0x01
    assert ver.check(bytes(bad), NOW) == "bad_signature"
    assert ver.counts == {
        "unsigned": 2,
        "bad_signature": 2,
        "ok": 1,
        "replay": 1,
        "stale_timestamp": 1,
    }


def test_forged_future_timestamp_does_not_lock_out_the_sender() -> None:
    ver = SignatureVerifier(KEY)
    forged = bytearray(_frame(_signer(OTHER, now=NOW + 1e6)))
    assert ver.check(bytes(forged), NOW) == "bad_signature"
    assert ver.check(_frame(_signer(KEY)), NOW) == "ok"


def test_truncated_signed_frame_is_malformed() -> None:
    ver = SignatureVerifier(KEY)
    assert ver.check(bytes([0xFD, 0, 1, 0, 0, 1, 1, 0, 0, 0]), NOW) == "malformed"


def test_bad_keys_are_refused() -> None:
    with pytest.raises(ValueError, match="32 bytes"):
        SignatureVerifier(b"short")
    with pytest.raises(ValueError, match="link_id"):
        signing.configure_outgoing(mavlink2.MAVLink(None), KEY, link_id=300, now_unix_s=NOW)
    assert signing.key_id(KEY) != signing.key_id(OTHER)
