"""Small URL helpers shared by the link modules."""

from __future__ import annotations

from urllib.parse import parse_qs, urlsplit

from ..errors import LinkError


def host_port(url: str, scheme: str, default_port: int | None = None) -> tuple[str, int]:
    parts = urlsplit(url)
    host = parts.hostname
    try:
        port = parts.port or default_port
    except ValueError:
        port = None
    if not host or port is None:
        raise LinkError(f"{url!r}: expected {scheme}://HOST:PORT", url)
    return host, port


def query(url: str) -> dict[str, str]:
    """The query parameters, last value wins: ``emu://?seed=3&link=usb`` → {"seed": "3", "link": "usb"}."""
    return {k: v[-1] for k, v in parse_qs(urlsplit(url).query, keep_blank_values=True).items()}


def after_scheme(url: str) -> str:
    """Everything between ``scheme://`` and the query: a path, a serial number, an address."""
    rest = url.split("://", 1)[1] if "://" in url else url
    return rest.split("?", 1)[0]
