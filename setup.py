"""Packages of the distribution (everything else is in pyproject.toml).

``configs/`` stays at the top of the repository (DESIGN.md's layout) and installs as the package
``servostack_configs``, so the shipped configs are found by name (``stack.catalog``) from a wheel.
pyproject.toml cannot map one directory to another package name beside an automatic package
search, hence this file.
"""
from setuptools import find_packages, setup

setup(packages=find_packages(include=["stack", "stack.*", "drivers", "drivers.*"]) + ["servostack_configs"],
      package_dir={"servostack_configs": "configs"})
