"""The `mjspace` command (entry point `mjspace.cli:main`)."""

from .commands import main

__all__ = ["main"]
