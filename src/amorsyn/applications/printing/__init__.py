"""Continuous-fiber printing with the ``extruder-path`` problem.

* :mod:`.plan` -- ``amorsyn plan``: one target curve -> a planned extruder path, its G-code and
  the fibers it lays (:mod:`.targets` reads the target, :mod:`.gcode` writes the listing,
  :mod:`.plots` draws the figure);
* :mod:`.calibrate`, :mod:`.calibrate_bullet` -- fit the leash or the Bullet simulator to printed
  sine waves (``amorsyn calibrate extruder-path``);
* :mod:`.crosscheck` -- the two simulators compared, and the leash fitted to Bullet;
* :mod:`.command` -- the ``plan`` subcommand (argparse only, so ``amorsyn --help`` stays fast).
"""
