"""Backend selection by name: the one list of backend kinds, each implementation imported lazily.

`companion.link.backend` holds the abstract `Backend` and the MAVLink/PX4 constants; the
implementations (`pymavlink_backend`, `mavsdk_backend`) import it. This module sits above
both, so nothing imports in a circle, and a flight with one backend never imports the other's
library (MAVSDK's binding is optional).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from companion.link.backend import Backend, BackendError
from companion.link.tlog import TlogWriter


def _pymavlink(url: str, tlog: TlogWriter | None) -> Backend:
    from companion.link.pymavlink_backend import PymavlinkBackend

    return PymavlinkBackend(url, tlog=tlog)


def _mavsdk(url: str, tlog: TlogWriter | None) -> Backend:
    from companion.link.mavsdk_backend import MavsdkBackend

    return MavsdkBackend(url, tlog=tlog)


# read-only: the kinds are fixed by the code, not registered at run time
BACKENDS: Mapping[str, Callable[[str, TlogWriter | None], Backend]] = MappingProxyType(
    {"pymavlink": _pymavlink, "mavsdk": _mavsdk}
)


def make_backend(kind: str, url: str, *, tlog: TlogWriter | None = None) -> Backend:
    """A new, unopened backend of `kind` ("pymavlink" or "mavsdk") for the link at `url`."""
    factory = BACKENDS.get(kind)
    if factory is None:
        choices = " or ".join(BACKENDS)
        raise BackendError(f"unknown backend {kind!r} (choose {choices})", field="--backend")
    return factory(url, tlog)
