"""The link URL grammar shared by the companion and the bundled simulator.

Accepted forms (one scheme each, no query strings):

- ``udpout://HOST:PORT``   send to HOST:PORT from an ephemeral local port; answer arrives there.
- ``udpin://HOST:PORT``    listen on HOST:PORT (PORT 0 = ephemeral); which sender it answers is the
  transport's choice (`companion.link.transport`: the companion locks onto its autopilot).
- ``tcpin://HOST:PORT``    listen for one TCP client at a time on HOST:PORT (PORT 0 = ephemeral).
- ``serial:///dev/PATH:BAUD``  a serial device (or a pty) in raw mode at BAUD (``:BAUD`` optional,
  default 57600).

HOST is an IPv4 address or a host name; PORT is 0..65535 (0 only for the listening schemes).
A malformed URL raises `UrlError`, whose message is one line: ``URL 'x': what is wrong``.
Pure: no sockets are opened here (see `companion.link.transport`).
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.errors import CargoDqError

SCHEMES = ("udpin", "udpout", "tcpin", "serial")
DEFAULT_BAUD = 57600
_LISTEN = ("udpin", "tcpin")


class UrlError(CargoDqError, ValueError):
    """A link URL that does not follow the grammar; str() is one clear line."""

    def __init__(self, url: str, what: str) -> None:
        super().__init__(f"URL {url!r}: {what}")
        self.url = url
        self.what = what


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed link URL. `host`/`port` for udp/tcp, `path`/`baud` for serial."""

    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 0

    @property
    def is_listening(self) -> bool:
        return self.scheme in _LISTEN

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.path}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"


def parse_url(url: str) -> LinkUrl:
    """Parse a link URL; raise `UrlError` with one line naming what is wrong."""
    if not isinstance(url, str) or not url:
        raise UrlError(str(url), "empty URL; expected e.g. udpout://127.0.0.1:14540")
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise UrlError(url, f"missing '://'; expected one of {', '.join(s + '://' for s in SCHEMES)}")
    scheme = scheme.lower()
    if scheme not in SCHEMES:
        raise UrlError(url, f"unknown scheme {scheme!r}; expected one of {', '.join(SCHEMES)}")
    if any(c in rest for c in "?#") or any(c.isspace() for c in rest):
        raise UrlError(url, "unexpected characters (query, fragment or whitespace)")
    if scheme == "serial":
        return _parse_serial(url, rest)
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise UrlError(url, "missing ':PORT'; expected HOST:PORT")
    if not host:
        raise UrlError(url, "missing HOST before ':PORT' (e.g. 127.0.0.1 or 0.0.0.0)")
    if "/" in host or "@" in host or ":" in host:
        raise UrlError(url, f"bad HOST {host!r}")
    port = _parse_int(url, port_text, "PORT")
    if not 0 <= port <= 65535:
        raise UrlError(url, f"PORT {port} out of range 0..65535")
    if port == 0 and scheme not in _LISTEN:
        raise UrlError(url, "PORT 0 is only allowed for listening schemes (udpin, tcpin)")
    return LinkUrl(scheme=scheme, host=host, port=port)


def _parse_serial(url: str, rest: str) -> LinkUrl:
    if not rest.startswith("/"):
        raise UrlError(url, "serial path must be absolute: serial:///dev/PATH:BAUD")
    path, sep, baud_text = rest.rpartition(":")
    if not sep:
        path, baud = rest, DEFAULT_BAUD
    else:
        baud = _parse_int(url, baud_text, "BAUD")
        if baud <= 0:
            raise UrlError(url, f"BAUD {baud} must be positive")
    if path in ("", "/") or path.endswith("/"):
        raise UrlError(url, f"bad serial device path {path!r}")
    return LinkUrl(scheme="serial", path=path, baud=baud)


def _parse_int(url: str, text: str, name: str) -> int:
    if not text or not text.isdigit():
        raise UrlError(url, f"{name} {text!r} is not a non-negative integer")
    return int(text)
