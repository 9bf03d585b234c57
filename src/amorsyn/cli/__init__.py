"""The ``amorsyn`` command line: ``main`` parses and dispatches; the commands' modules import
their heavy dependencies only when they run."""

from .main import main as main
