"""MAVLink 2 signing: the key file, and signing set up on either end of a link.

The key file holds 32 bytes as 64 hex digits, or a passphrase whose SHA-256 is the key
(MAVProxy's ``signing setup PASSPHRASE`` convention). With a key every outgoing packet is
signed and every incoming packet without a valid signature is rejected by pymavlink's
parser and counted (``reject_count``); packets from an unexpected system id are
counted by the link as foreign.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

__all__ = ["load_key", "enable_signing", "sign_mav", "signing_counts"]

_EPOCH_2015 = 1420070400


def load_key(path: Path) -> bytes:
    from ebca.model.spec import SpecError

    try:
        text = path.read_bytes().strip()
    except OSError as exc:
        raise SpecError(str(path), "--signing-key", "a readable key file", exc.strerror) from None
    if not text:
        raise SpecError(str(path), "--signing-key", "64 hex digits or a passphrase", "an empty file")
    try:
        if len(text) == 64:
            return bytes.fromhex(text.decode("ascii"))
    except (ValueError, UnicodeDecodeError):
        pass
    return hashlib.sha256(text).digest()


def _reject(_mav, _msg_id) -> bool:
    return False  # counted by pymavlink as reject_count


def sign_mav(mav, key: bytes, link_id: int = 0) -> None:
    """Sign outgoing and reject unsigned incoming on a bare pymavlink MAVLink object."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.allow_unsigned_callback = _reject
    mav.signing.link_id = link_id
    mav.signing.timestamp = int((max(time.time(), _EPOCH_2015) - _EPOCH_2015) * 100_000)


def enable_signing(conn, key: bytes) -> None:
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=_reject, link_id=1)


def signing_counts(mav) -> dict[str, int]:
    s = mav.signing
    return {"good": s.goodsig_count, "bad": s.badsig_count, "rejected": s.reject_count,
            "unsigned_accepted": s.unsigned_count}
