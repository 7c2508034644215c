"""Links opened through ``POST /vehicles``, by policy: where they may go, how many, removal.

``POST /vehicles {"address": ...}`` makes the service open a socket on the operator's
machine: a TCP connection to a host, UDP heartbeats to a target, a new listener. Left
open that is a port scanner and a reflector for anyone who can reach the API, so:

* the host is resolved once and the link opened to that IP (a name that re-resolves
  elsewhere later changes nothing), and the IP must lie in an allowed network
  (:attr:`ConnectPolicy.networks`; default loopback, ``serve --allow-connect`` adds
  hosts and networks) or the name be allowed as written (:attr:`ConnectPolicy.names`);
  a listener's bind address (``udpin:``/``tcpin:``) likewise;
* at most :attr:`ConnectPolicy.max_links` links are open at once;
* a connection that fails is one message whatever the cause (refused, unreachable, timed
  out: the API must not tell open from filtered ports), the cause goes to the log; out of
  file descriptors is 503;
* :meth:`ApiLinks.remove` closes a link opened here once no other vehicle is heard on it;
* posting the address of a link opened here whose peer vanished (an autopilot that
  restarted) replaces that link instead of answering 409.
"""

from __future__ import annotations

import asyncio
import dataclasses
import errno
import ipaddress
import logging
import socket
from collections.abc import Sequence
from dataclasses import dataclass

from gcs.link.address import LinkAddress, parse_address
from gcs.link.transport import Link, TcpLink
from gcs.live.ground_link import GroundLink

logger = logging.getLogger(__name__)

LOOPBACK = ("127.0.0.0/8", "::1/128")
"""What ``POST /vehicles`` may reach without ``--allow-connect``."""
CONNECT_TIMEOUT_S = 5.0
RESOLVE_TIMEOUT_S = 5.0
FD_EXHAUSTED = frozenset({errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM})
"""``OSError`` numbers of a process (or system) out of descriptors or buffers: 503."""
FD_EXHAUSTED_MESSAGE = "out of file descriptors: try again later"

IpNetwork = ipaddress.IPv4Network | ipaddress.IPv6Network


class LinkRefused(Exception):
    """A link the policy or the network refuses; ``status_code`` is the HTTP status."""

    def __init__(self, status_code: int, message: str) -> None:
        super().__init__(message)
        self.status_code = status_code
        self.message = message


@dataclass(frozen=True, kw_only=True, slots=True)
class ConnectPolicy:
    """Where ``POST /vehicles`` may open links, and how many.

    Attributes
    ----------
    networks : tuple of IPv4Network / IPv6Network
        Resolved addresses allowed (default :data:`LOOPBACK`).
    names : frozenset of str
        Host names allowed as written (lower case), whatever they resolve to.
    max_links : int
        Links open through the API at once.
    """

    networks: tuple[IpNetwork, ...]
    names: frozenset[str] = frozenset()
    max_links: int = 16

    @classmethod
    def of(cls, allow: Sequence[str], max_links: int) -> ConnectPolicy:
        """From ``--allow-connect`` entries (IP, CIDR network or host name) on top of
        loopback; ValueError names an entry that is none of these."""
        networks: list[IpNetwork] = [ipaddress.ip_network(n) for n in LOOPBACK]
        names: set[str] = set()
        for entry in allow:
            text = entry.strip()
            try:
                networks.append(ipaddress.ip_network(text, strict=False))
                continue
            except ValueError:
                pass
            # a host name: the address parser's rules (no blanks, control characters ...)
            parse_address(f"tcp:{text}:1")
            names.add(text.lower())
        return cls(networks=tuple(networks), names=frozenset(names), max_links=max_links)

    def allows(self, host: str, ip: str) -> bool:
        """Whether ``host`` (as written) resolved to ``ip`` may be reached."""
        if host.lower() in self.names:
            return True
        addr = ipaddress.ip_address(ip.split("%", 1)[0])
        return any(addr in net for net in self.networks)


def _peer_gone(link: Link) -> bool:
    """Whether ``link``'s peer vanished: a ``tcp`` client without its connection (the
    autopilot restarted or dropped it; the link's own reconnection has not got through), or
    a link on which no vehicle was heard within the route expiry."""
    if isinstance(link, TcpLink) and not link.address.listening and not link.connected:
        return True
    return not link.routes


class ApiLinks:
    """The links ``POST /vehicles`` opened on a ground link (module docstring)."""

    def __init__(self, ground: GroundLink, policy: ConnectPolicy) -> None:
        self.ground = ground
        self.policy = policy
        self.opened: list[Link] = []

    async def open(self, text: str) -> str:
        """Resolve, check and open ``text`` (a link address); the address opened.

        Raises
        ------
        ValueError
            Not a link address (422).
        LinkRefused
            403 not allowed, 409 already open / too many / cannot connect, 422 a host that
            does not resolve, 503 out of file descriptors.
        """
        wanted = parse_address(text)
        if len(self.opened) >= self.policy.max_links:
            raise LinkRefused(
                409,
                f"{self.policy.max_links} links are open through the API already "
                "(DELETE /vehicles/{sysid} closes one)",
            )
        address = dataclasses.replace(wanted, host=await self._resolve(wanted))
        for existing in self.ground.links.links:
            if address.port != 0 and str(existing.address) in (str(address), str(wanted)):
                if existing not in self.opened or not _peer_gone(existing):
                    raise LinkRefused(409, f"already connected to {existing.address}")
                logger.info("POST /vehicles: %s lost its peer; replaced", existing.address)
                existing.close()  # an autopilot that restarted: a new link, not a 409
                self.opened.remove(existing)
                self.ground.remove(existing)
        link = self.ground.open(str(address))
        try:
            await asyncio.wait_for(link.start(), CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            link.close()
            logger.info("POST /vehicles: cannot open %s: %r", address, exc)
            if isinstance(exc, OSError) and exc.errno in FD_EXHAUSTED:
                raise LinkRefused(503, FD_EXHAUSTED_MESSAGE) from None
            raise LinkRefused(
                409, f"cannot open {wanted}: no connection (refused, unreachable or timed out)"
            ) from None
        self.ground.add(link)
        self.opened.append(link)
        return str(link.address)

    async def _resolve(self, address: LinkAddress) -> str:
        """The IP ``address.host`` stands for, if the policy allows it (IPv4 first)."""
        host = address.host
        kind = socket.SOCK_DGRAM if address.is_udp else socket.SOCK_STREAM
        try:
            infos = await asyncio.wait_for(
                asyncio.get_running_loop().getaddrinfo(host, address.port, type=kind),
                RESOLVE_TIMEOUT_S,
            )
        except OSError as exc:
            if exc.errno in FD_EXHAUSTED:
                raise LinkRefused(503, FD_EXHAUSTED_MESSAGE) from None
            raise LinkRefused(422, f"cannot resolve host {host!r}") from None
        except (TimeoutError, UnicodeError, ValueError):
            raise LinkRefused(422, f"cannot resolve host {host!r}") from None
        ips = sorted({str(info[4][0]) for info in infos}, key=lambda ip: ":" in ip)
        if not ips:
            raise LinkRefused(422, f"cannot resolve host {host!r}")
        ip = ips[0]
        if not self.policy.allows(host, ip):
            raise LinkRefused(
                403,
                f"host {host!r} ({ip}) is not allowed: POST /vehicles reaches loopback only, "
                "unless the operator allows more (serve --allow-connect HOST|NETWORK)",
            )
        return ip

    def remove(self, sysid: int) -> list[str]:
        """Forget ``sysid``'s routes; close each link opened here that carries it and no
        other vehicle. Returns the addresses of the links closed."""
        closed = []
        for link in list(self.opened):
            heard = set(link.routes)
            if sysid in heard and heard <= {sysid}:
                link.close()
                self.opened.remove(link)
                self.ground.remove(link)
                closed.append(str(link.address))
        for link in self.ground.links.links:
            link.forget_route(sysid)
        return closed
