"""Backend selection by name: the one list of backend kinds, each implementation imported lazily.

`companion.link.backend` holds the abstract `Backend` and the MAVLink/PX4 constants; the
implementations (`pymavlink_backend`, `mavsdk_backend`) import it. This module sits above
both, so nothing imports in a circle, and a flight with one backend never imports the other's
library (MAVSDK's binding is optional). At import it needs only the standard library, so the
mission schema takes its list of kinds from here (`companion.mission.schema.BACKENDS`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where a backend is made: the mission schema reads BACKENDS's
    # kinds without pulling in asyncio and the MAVLink libraries
    from companion.link.backend import Backend
    from companion.link.tlog import TlogWriter


@dataclass(frozen=True, slots=True)
class LinkSecurity:
    """What the link checks besides the peer: MAVLink 2 signing and extra read-only sources."""

    signing_key_path: str | None = None
    require_signing: bool = False
    # (host, port) of senders whose datagrams are read but never answered (e.g. a mocap bridge)
    extra_sources: tuple[tuple[str, int], ...] = ()


def _pymavlink(url: str, tlog: TlogWriter | None, sec: LinkSecurity) -> Backend:
    from companion.link.pymavlink_backend import PymavlinkBackend

    return PymavlinkBackend(
        url,
        tlog=tlog,
        signing_key_path=sec.signing_key_path,
        require_signing=sec.require_signing,
        extra_sources=sec.extra_sources,
    )


def _mavsdk(url: str, tlog: TlogWriter | None, sec: LinkSecurity) -> Backend:
    from companion.link.backend import BackendError
    from companion.link.mavsdk_backend import MavsdkBackend

    if sec.extra_sources:
        raise BackendError("extra read-only sources need the pymavlink backend", field="--backend")
    return MavsdkBackend(
        url, tlog=tlog, signing_key_path=sec.signing_key_path, require_signing=sec.require_signing
    )


# read-only: the kinds are fixed by the code, not registered at run time
BACKENDS: Mapping[str, Callable[[str, TlogWriter | None, LinkSecurity], Backend]] = MappingProxyType(
    {"pymavlink": _pymavlink, "mavsdk": _mavsdk}
)


def make_backend(
    kind: str,
    url: str,
    *,
    tlog: TlogWriter | None = None,
    security: LinkSecurity = LinkSecurity(),
) -> Backend:
    """A new, unopened backend of `kind` ("pymavlink" or "mavsdk") for the link at `url`."""
    from companion.link.backend import BackendError
    factory = BACKENDS.get(kind)
    if factory is None:
        choices = " or ".join(BACKENDS)
        raise BackendError(f"unknown backend {kind!r} (choose {choices})", field="--backend")
    return factory(url, tlog, security)
