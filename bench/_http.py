"""One HTTP/1.1 response read off a keep-alive connection (the benches' raw-socket clients)."""

from __future__ import annotations


async def read_response(reader) -> tuple[bytes, bytes]:
    """The status line and the body (sized by Content-Length) of the next response on ``reader``."""
    status = await reader.readline()
    length = 0
    while True:
        line = await reader.readline()
        if line in (b"\r\n", b""):
            break
        name, _, value = line.partition(b":")
        if name.lower() == b"content-length":
            length = int(value)
    return status, await reader.readexactly(length)
