"""Errors of the ``Rig`` facade (re-exported by ``rig.rig``)."""

from __future__ import annotations


class RigError(RuntimeError):
    """The rig cannot do what was asked (not connected, no answer...)."""


class RigFaulted(RigError):
    """A command was refused because faults are latched; call ``reset_faults()`` first."""
