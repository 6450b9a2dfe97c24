"""The exception root: rendering of the context, one root for the link errors, pickling."""

from __future__ import annotations

import pickle

import pytest

from companion.control.gains import GainsError
from companion.errors import CargoDqError
from companion.link.backend import BackendError
from companion.link.transport import TransportClosed, TransportError
from companion.link.url import UrlError, parse_url


@pytest.mark.parametrize(
    ("context", "expected"),
    [
        ({}, "bad value"),
        ({"file": "m.yaml"}, "m.yaml: bad value"),
        (
            {"file": "m.yaml", "line": 7, "field": "limits.tilt_max_deg"},
            "m.yaml:7: limits.tilt_max_deg: bad value",
        ),
        ({"line": 7, "field": "rate_hz"}, "rate_hz: bad value"),  # a line without a file says nothing
        ({"link": "udpin://127.0.0.1:0"}, "udpin://127.0.0.1:0: bad value"),
        ({"field": "--backend", "link": "udpout://h:1"}, "--backend: udpout://h:1: bad value"),
    ],
)
def test_context_renders_as_one_line(context: dict[str, object], expected: str) -> None:
    err = CargoDqError("bad value", **context)
    assert str(err) == expected
    assert err.message == "bad value"
    assert "\n" not in str(err)


def test_link_errors_share_the_root_and_keep_their_stdlib_base() -> None:
    with pytest.raises(UrlError) as info:
        parse_url("tcpout://127.0.0.1:5")
    url_err = info.value
    assert isinstance(url_err, CargoDqError) and isinstance(url_err, ValueError)
    assert str(url_err).startswith("URL 'tcpout://127.0.0.1:5': ")
    assert issubclass(TransportClosed, TransportError)
    assert issubclass(TransportError, CargoDqError) and issubclass(TransportError, ConnectionError)
    assert issubclass(BackendError, CargoDqError)
    g = GainsError("k_pv.dual[2]", "must be positive")
    assert isinstance(g, ValueError) and isinstance(g, CargoDqError)
    assert (g.field, g.message) == ("k_pv.dual[2]", "must be positive")
    assert str(g) == "k_pv.dual[2]: must be positive"


def test_errors_survive_pickling_with_their_context() -> None:
    for err in (
        CargoDqError("m", file="f.yaml", line=3, field="x"),
        GainsError("k_q", "bad"),
        UrlError("udp://x", "unknown scheme"),
        TransportError("no route", link="udpout://10.0.0.1:1"),
    ):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err)
        assert str(back) == str(err)
        assert back.__dict__ == err.__dict__
