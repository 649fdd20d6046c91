"""The ``boiler-ctrl`` command line: ``cli.main`` is the entry point; every other module is one
command with ``add_parser(sub)`` and its handler. May import every other layer; nothing imports it.
"""
