"""The configs shipped with servostack, installed as the package ``servostack_configs``.

The YAML files beside this file are package data; ``stack.catalog`` finds them by name
(``servostack run paper_simulation``) through :mod:`importlib.resources`.  Nothing to import.
"""
