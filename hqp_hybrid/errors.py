"""Exceptions raised by hqp_hybrid."""

from __future__ import annotations


class HqpHybridError(Exception):
    """Base class of the library's own errors."""


class SolverNotFound(HqpHybridError):
    """A QP backend was asked for that is not installed (the message names what to install)."""
