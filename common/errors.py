"""Errors every service shares: a coded ServiceError becomes an error reply (``valet.ErrorReply``)."""

from __future__ import annotations


class UndeclaredKeyError(RuntimeError):
    """A service tried to publish on a key it did not declare."""


class ServiceError(Exception):
    """Raised by a query handler, a validator or a client: an error reply with ``code`` and message.

    Codes in use: ``decode``, ``encoding``, ``schema``, ``type``, ``size``, ``validation``, ``handler``
    (a bug), ``busy``, ``shutdown``, ``timeout``, ``unavailable`` (no live worker), ``state``,
    ``diverged``; a service may add its own.
    """

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


class ValidationError(ServiceError):
    def __init__(self, message: str):
        super().__init__("validation", message)
