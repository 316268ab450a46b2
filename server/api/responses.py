"""The documented error responses the routes share (entries of their OpenAPI ``responses``)."""

from __future__ import annotations

from typing import Any

from server.api.schemas import ErrorOut, FieldErrors

__all__ = ["BODY", "E400", "E401", "E413", "E422", "E503", "error"]

Doc = dict[str, Any]


def error(description: str) -> Doc:
    """An error response documented with the ``ErrorOut`` body."""
    return {"model": ErrorOut, "description": description}


E400 = error("The body cannot be read (not UTF-8 / JSON)")
E401 = error("Missing or wrong API token (if the server has one)")
E413 = error("The body is larger than max_request_bytes")
E503 = error("The server is shutting down")
E422: Doc = {"model": FieldErrors, "description": "Invalid input; 'loc' names the field"}
BODY: dict[int | str, Doc] = {400: E400, 401: E401, 413: E413}
"""What a route that reads a body and changes state may answer besides its own errors."""
