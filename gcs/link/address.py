"""pymavlink-style link addresses: ``udpin:HOST:PORT``, ``udpout:``, ``udp:``, ``tcp:``, ``tcpin:``.

``udp:`` means ``udpin:`` (listen), as in pymavlink's ``mavlink_connection``;
``tcp:`` connects to a server (ArduPilot SITL serves tcp:5760), ``tcpin:``
listens for TCP clients. A host may be a name, an IPv4 address or a bracketed
IPv6 address (``udpin:[::1]:14550``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

LinkKind = Literal["udpin", "udpout", "tcp", "tcpin"]

_KINDS: dict[str, LinkKind] = {
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcp": "tcp",
    "tcpin": "tcpin",
}
_LISTENING: frozenset[str] = frozenset({"udpin", "tcpin"})

#: Where the GCS listens by default: vehicles send to udp 14550 (ARCHITECTURE.md "MAVLink").
DEFAULT_LISTEN = "udpin:0.0.0.0:14550"


@dataclass(frozen=True, kw_only=True, slots=True)
class LinkAddress:
    """One validated link endpoint.

    Attributes
    ----------
    kind : {"udpin", "udpout", "tcp", "tcpin"}
        ``*in`` kinds bind and listen at (host, port); the others send/connect to it.
    host : str
        Host name or address (without IPv6 brackets).
    port : int
        0..65535; 0 (an ephemeral port) is allowed only for listening kinds.
    """

    kind: LinkKind
    host: str
    port: int

    def __post_init__(self) -> None:
        if self.kind not in _KINDS.values():
            raise ValueError(f"unknown link kind {self.kind!r}")
        _check_host(self.host)
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.port == 0 and not self.listening:
            raise ValueError(f"{self.kind} needs a port > 0 to send to")

    @property
    def listening(self) -> bool:
        """True for ``udpin``/``tcpin`` (we bind), False for ``udpout``/``tcp``."""
        return self.kind in _LISTENING

    @property
    def is_udp(self) -> bool:
        """True for the datagram kinds."""
        return self.kind in ("udpin", "udpout")

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.kind}:{host}:{self.port}"


def _check_host(host: str) -> None:
    """A host name or IP address as DNS and the socket calls take it, else ValueError: no
    blank, control character or empty label, labels of at most 63 characters, at most
    253 in all (RFC 1035 section 2.3.4)."""
    if not host or any(c.isspace() or ord(c) < 0x20 or ord(c) == 0x7F for c in host):
        raise ValueError(f"bad host {host!r}: empty, blank or a control character")
    if ":" in host:  # an IPv6 address (brackets already taken off)
        return
    try:
        ascii_host = host.encode("idna").decode("ascii")
    except UnicodeError as exc:
        raise ValueError(f"bad host name {host!r}: {exc}") from None
    labels = ascii_host.rstrip(".").split(".")
    if len(ascii_host) > 253 or any(not 1 <= len(label) <= 63 for label in labels):
        raise ValueError(f"bad host name {host!r}: labels of 1-63 characters, 253 in all")


def parse_address(text: str) -> LinkAddress:
    """Parse ``KIND:HOST:PORT`` into a :class:`LinkAddress`.

    Raises
    ------
    ValueError
        With a message naming the problem (unknown kind, missing or bad port,
        empty host).
    """
    if not isinstance(text, str):
        raise ValueError(f"link address must be a string, got {type(text).__name__}")
    kind_text, sep, rest = text.strip().partition(":")
    if not sep:
        raise ValueError(f"link address {text!r} must look like udpin:HOST:PORT")
    kind = _KINDS.get(kind_text.lower())
    if kind is None:
        raise ValueError(
            f"unknown link kind {kind_text!r} in {text!r}; use one of {sorted(_KINDS)}"
        )
    if rest.startswith("["):
        host, bracket, tail = rest[1:].partition("]")
        if not bracket or not tail.startswith(":"):
            raise ValueError(f"bad IPv6 address in {text!r}; use [ADDR]:PORT")
        port_text = tail[1:]
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise ValueError(f"link address {text!r} needs HOST:PORT after the kind")
    if not host:
        raise ValueError(f"link address {text!r} has an empty host")
    if not port_text.isdigit():
        raise ValueError(f"bad port {port_text!r} in {text!r}")
    return LinkAddress(kind=kind, host=host, port=int(port_text))
