"""Shared test configuration.

``pytester`` tests the ``maacc_mj.testing`` plugin (itself loaded through its ``pytest11``
entry point, so its fixtures ``maacc_run`` / ``maacc_scenario`` are available everywhere).
"""
pytest_plugins = ["pytester"]
