"""Kept importable for the API reference's old name: the module is :mod:`torchsgfp.safety.dense`."""
from .safety.dense import *  # noqa: F401,F403
from .safety.dense import __all__  # noqa: F401
