"""Applications: tools for one use of a problem, built on the core and that problem's package.

Problems never import from here. An application adds ``amorsyn`` subcommands through the command
hook (:mod:`amorsyn.cli.commands`) and calibrations through :data:`amorsyn.cli.commands.CALIBRATIONS`.
"""
