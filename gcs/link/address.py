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
        if not self.host or any(c.isspace() for c in self.host):
            raise ValueError(f"bad host {self.host!r}")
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
