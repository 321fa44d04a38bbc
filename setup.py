"""Shim so that ``colcon build`` (colcon-core issue 208) can build this pyproject package."""
from setuptools import setup

setup()
