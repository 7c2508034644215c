"""Settings of ``delaygcs serve``: pydantic-settings from ``DELAYGCS_*`` environment variables.

Nothing is read at import time: :func:`load_settings` builds a :class:`Settings`
(command-line values override the environment), :func:`api.main.create_app`
keeps it on the app and :func:`api.deps.get_settings` serves it to the routes
as an overridable dependency.
"""

from __future__ import annotations

import ipaddress
import socket
from pathlib import Path
from typing import Any

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from api.links import ConnectPolicy
from gcs.link import signing
from gcs.link.address import DEFAULT_LISTEN


class Settings(BaseSettings):
    """Everything the service is configured with (env prefix ``DELAYGCS_``)."""

    model_config = SettingsConfigDict(env_prefix="DELAYGCS_", frozen=True, extra="ignore")

    listen: str = Field(
        default=DEFAULT_LISTEN,
        description="MAVLink link the GCS listens on (pymavlink-style address)",
    )
    host: str = Field(default="127.0.0.1", description="HTTP bind address")
    port: int = Field(default=8000, ge=0, le=65535, description="HTTP port")
    data_dir: Path = Field(default=Path("data"), description="mission logs and the database")
    db_path: Path | None = Field(
        default=None, description="SQLite mission store; default DATA_DIR/missions.sqlite3"
    )
    api_token: str | None = Field(
        default=None,
        description="if set, every route but the viewer's page needs "
        "'Authorization: Bearer TOKEN' (reads too, unless public_reads)",
    )
    public_reads: bool = Field(
        default=False, description="with a token, reading routes are open to anyone"
    )
    insecure_no_token: bool = Field(
        default=False,
        description="serve on a non-loopback host without a token (refused otherwise)",
    )
    allowed_hosts: list[str] = Field(
        default_factory=list,
        description="Host header values accepted besides the loopback names and the bind "
        "host ('*': any); others get 400 (a DNS-rebinding page names its own host)",
    )
    max_missions: int = Field(
        default=4, ge=1, le=64, description="missions flying at once (429 beyond)"
    )
    allow_connect: list[str] = Field(
        default_factory=list,
        description="hosts (names as written) and networks (IP or CIDR) POST /vehicles may "
        "open links to or listen on, besides loopback (api.links)",
    )
    max_links: int = Field(
        default=16, ge=0, le=256, description="links POST /vehicles may have open at once"
    )
    forward_mavlink: bool = Field(
        default=True,
        description="route MAVLink between the vehicles and the ground stations named in "
        "'forward' (and, with forward_learn, those that announce themselves)",
    )
    forward: list[str] = Field(
        default_factory=list,
        description="ground stations to forward the vehicles' MAVLink to, as udpout:HOST:PORT "
        "(or HOST:PORT); what they send goes to the vehicles",
    )
    forward_learn: bool = Field(
        default=False,
        description="also forward to senders of a ground station HEARTBEAT (QGroundControl, "
        "MAVProxy) on the GCS's port, at most forward_max_learnt, sharing the vehicles' bytes",
    )
    forward_max_learnt: int = Field(default=4, ge=0, le=64)

    param_timeout_s: float = Field(
        default=1.0, gt=0, le=30, description="PARAM_SET read-back wait per try, s (+ delays)"
    )
    mission_timeout_s: float = Field(
        default=120.0, gt=0, description="default give-up time of a mission, s"
    )
    event_heartbeat_s: float = Field(
        default=1.0, gt=0, le=60, description="SSE heartbeat period, s"
    )
    signing_key_file: Path | None = Field(
        default=None,
        description="MAVLink 2 signing: a file holding a passphrase; the key is its SHA-256 "
        "(as MAVProxy's 'signing setup'). The GCS then signs all it sends and accepts and "
        "forwards only frames signed with it",
    )
    signing_key: SecretStr | None = Field(
        default=None,
        description="the signing passphrase itself (DELAYGCS_SIGNING_KEY), if no key file",
    )

    @field_validator("allow_connect")
    @classmethod
    def _allow_connect(cls, v: list[str]) -> list[str]:
        ConnectPolicy.of(v, 1)  # ValueError names a bad entry
        return v

    def connect_policy(self) -> ConnectPolicy:
        """Where ``POST /vehicles`` may open links (:mod:`api.links`)."""
        return ConnectPolicy.of(self.allow_connect, self.max_links)

    @field_validator("forward")
    @classmethod
    def _forward(cls, v: list[str]) -> list[str]:
        for text in v:
            _forward_addr(text)
        return v

    def forward_addresses(self) -> list[tuple[str, int]]:
        """(IP, port) of every named ground station, host names resolved once (now).

        Raises
        ------
        ValueError
            A host that does not resolve (the message names it).
        """
        out = []
        for text in self.forward:
            host, port = _forward_addr(text)
            try:
                info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
            except OSError as exc:
                raise ValueError(f"forward: cannot resolve {host!r}: {exc}") from None
            out.append((str(info[0][4][0]), port))
        return out

    @field_validator("signing_key_file", "signing_key", mode="before")
    @classmethod
    def _empty_is_unset(cls, v: Any) -> Any:
        # an exported but empty DELAYGCS_SIGNING_KEY(_FILE) means "no signing", as in
        # gcs.link.signing.key_from_environment (not the file "." or an empty passphrase)
        return None if v == "" else v

    def accepted_hosts(self) -> frozenset[str]:
        """Host header names (no port, lower case) the API answers: loopback names, the bind
        host unless it is a wildcard, and :attr:`allowed_hosts`."""
        names = {"localhost", "127.0.0.1", "::1", *(h.lower() for h in self.allowed_hosts)}
        if self.host not in ("0.0.0.0", "::", ""):
            names.add(self.host.lower())
        return frozenset(names)

    def open_bind_refused(self) -> str | None:
        """Why this HTTP bind is refused (None: it is not): a non-loopback host without a
        token, unless :attr:`insecure_no_token`."""
        if self.api_token is not None or self.insecure_no_token or _is_loopback(self.host):
            return None
        return (
            f"HTTP on {self.host} without a token: anyone who reaches it may fly the "
            "vehicles; set DELAYGCS_API_TOKEN, or pass --insecure-no-token"
        )

    @property
    def database(self) -> Path:
        """The SQLite file in use."""
        return self.db_path if self.db_path is not None else self.data_dir / "missions.sqlite3"

    def signing_secret(self) -> bytes | None:
        """The 32-byte signing key: from ``signing_key_file``, else ``signing_key``; None: off.

        Raises
        ------
        ValueError
            Unreadable file or invalid passphrase; the message names the file or
            the variable, never the passphrase.
        """
        if self.signing_key_file is not None:
            return signing.read_key_file(self.signing_key_file)
        if self.signing_key is not None:
            try:
                return signing.key_from_passphrase(self.signing_key.get_secret_value().strip())
            except ValueError as exc:
                raise ValueError(f"{signing.ENV_KEY}: {exc}") from exc
        return None


def load_settings(**overrides: Any) -> Settings:
    """Settings from the environment, with ``overrides`` (None values ignored) on top."""
    given = {k: v for k, v in overrides.items() if v is not None}
    return Settings(**given)


def _is_loopback(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _forward_addr(text: str) -> tuple[str, int]:
    """``udpout:HOST:PORT`` or ``HOST:PORT`` -> (HOST, PORT); ValueError with the reason."""
    body = text[len("udpout:") :] if text.startswith("udpout:") else text
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"forward: expected udpout:HOST:PORT, got {text!r}")
    if any(ord(c) < 33 or ord(c) == 127 for c in host):
        raise ValueError(f"forward: control character or space in host {text!r}")
    return host, int(port)
