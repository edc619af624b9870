"""The MAVLink link-URL grammar, once for every command line and both ends of the link.

``SCHEME:HOST:PORT`` or ``SCHEME://HOST:PORT`` (MAVSDK's spelling), with SCHEME one of

* ``udpin``  -- bind HOST:PORT and listen (vehicles send to us); PORT 0 lets the OS choose;
* ``udpout`` -- send to HOST:PORT from an OS-chosen local port;
* ``udp``    -- pymavlink's and MAVProxy's plain form: a listener where the caller listens
  (``--mavlink``), a destination where the caller sends (``--mavlink-out``, ``--forward``).

A caller names the schemes it accepts; anything else is a :class:`LinkUrlError` (a
``ValueError``) that quotes the URL and says what was expected.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

__all__ = ["LinkUrl", "LinkUrlError", "parse_link_url", "SCHEMES"]

SCHEMES = ("udpin", "udpout", "udp")


class LinkUrlError(ValueError):
    """A link URL that does not follow the grammar above."""


@dataclass(frozen=True)
class LinkUrl:
    scheme: str
    host: str
    port: int

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    def __str__(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_link_url(url: str, allowed: tuple[str, ...] = SCHEMES, *, resolve: bool = True) -> LinkUrl:
    """``"udpin:127.0.0.1:14550"`` -> ``LinkUrl("udpin", "127.0.0.1", 14550)``.

    ``allowed``: the schemes this caller accepts. ``resolve``: check that HOST resolves to an
    IPv4 address (a typo in a host name is then an error at start-up, not a silent no-op).
    """
    want = " or ".join(f"{s}:HOST:PORT" for s in allowed)
    if not isinstance(url, str):
        raise LinkUrlError(f"link URL {url!r} must be a string like {want}")
    s = url.strip()
    scheme, sep, rest = s.partition(":")
    if not sep or scheme not in allowed:
        raise LinkUrlError(f"link URL {url!r}: expected {want}")
    if rest.startswith("//"):
        rest = rest[2:]
    host, sep, port_s = rest.rpartition(":")
    if not sep or not host or ":" in host or not port_s.isdigit():
        raise LinkUrlError(f"link URL {url!r}: expected {want}")
    port = int(port_s)
    lo = 0 if scheme == "udpin" else 1
    if not lo <= port <= 65535:
        raise LinkUrlError(f"link URL {url!r}: port {port} must be in {lo}..65535")
    if resolve:
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            try:
                socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
            except socket.gaierror as exc:
                raise LinkUrlError(f"link URL {url!r}: cannot resolve host {host!r} ({exc.strerror})") from None
    return LinkUrl(scheme, host, port)
