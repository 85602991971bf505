"""Kept importable for the API reference's old name: the module is :mod:`torchsgfp.safety.witness`."""
from .safety.witness import *  # noqa: F401,F403
from .safety.witness import __all__  # noqa: F401
