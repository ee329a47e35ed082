"""Errors with stable codes: one enum (render.proto's ErrorCode) for protobuf and REST alike.

REST answers {"error": {"code": "unknown_dataset", "message": "..."}}: the enum name, lower case,
without its prefix. No stack trace ever reaches a client.
"""
from __future__ import annotations

from .protocol import render

_STATUS = {
    render.ERROR_CODE_INVALID_REQUEST: 400,
    render.ERROR_CODE_UNKNOWN_DATASET: 404,
    render.ERROR_CODE_UNKNOWN_TRANSFER_FUNCTION: 400,
    render.ERROR_CODE_OVERLOADED: 503,
    render.ERROR_CODE_UNAVAILABLE: 503,
    render.ERROR_CODE_INTERNAL: 500,
    render.ERROR_CODE_UNAUTHORIZED: 401,
    render.ERROR_CODE_NOT_FOUND: 404,
    render.ERROR_CODE_TOO_LARGE: 413,
    render.ERROR_CODE_RATE_LIMITED: 429,
    render.ERROR_CODE_CONFLICT: 409,
    render.ERROR_CODE_DEADLINE_EXCEEDED: 504,
}


def code_name(code: int) -> str:
    return render.ErrorCode.Name(code).removeprefix("ERROR_CODE_").lower()


class ApiError(Exception):
    """A failure a client can act on: a code from ErrorCode and a message naming the problem."""

    def __init__(self, code: int, message: str):
        # A message may quote what a client sent, and JSON's escapes let a client send lone
        # surrogates, which no answer can encode: they are written as escapes.
        message = message.encode("utf-8", "backslashreplace").decode("utf-8")
        super().__init__(message)
        self.code = code
        self.message = message

    @property
    def status(self) -> int:
        return _STATUS.get(self.code, 500)

    def body(self) -> dict:
        return {"error": {"code": code_name(self.code), "message": self.message}}

    def proto(self) -> "render.Error":
        return render.Error(code=self.code, message=self.message)


def invalid(message: str) -> ApiError:
    return ApiError(render.ERROR_CODE_INVALID_REQUEST, message)


def not_found(message: str) -> ApiError:
    return ApiError(render.ERROR_CODE_NOT_FOUND, message)
