"""Typed errors raised by the numerical core.

The Blender layer turns each of these into one ``report({'ERROR'}, ...)``.
"""


class MorphError(ValueError):
    """Bad input or an impossible morph; the message says what to change."""


class Cancelled(Exception):
    """The caller set the ``cancel`` event; no result was produced."""
