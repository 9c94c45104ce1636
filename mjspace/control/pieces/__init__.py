"""The pieces a controller is composed of; every module here registers its piece by name.

Today's: ``closed_chain`` (the task, hard rows), ``manipulability`` (the objective),
``rate_limit`` (bounds), ``regularisation`` (the joint-rate cost), ``null_space_gradient``
(gradient projection's closed-form term); and, off unless a scenario names them in
``controller.pieces``: ``base_attitude`` (the base's angular rate and rotation, issue 15).
A new piece is one new module in this package (see :mod:`.base`); it is found and
registered on import.
"""

from __future__ import annotations

import importlib
import pkgutil

from .base import PIECES, THETADOT, Layout, Piece, register

__all__ = ["PIECES", "THETADOT", "Layout", "Piece", "register"]

for _m in pkgutil.iter_modules(__path__):
    if _m.name != "base":
        importlib.import_module(f"{__name__}.{_m.name}")
