"""ServoIO implementations: ``sim`` (in-process simulated servo), ``can`` (python-can), registry.

Drivers import the ServoIO contract from :mod:`stack` and nothing of the controller.
"""
