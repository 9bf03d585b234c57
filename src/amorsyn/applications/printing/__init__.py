"""Continuous-fiber printing with the ``extruder-path`` problem.

* :mod:`.job` -- ``amorsyn plan DRAWING``: every path of a drawing -> one printer program
  (:mod:`.drawings` reads the drawing through :mod:`.svg` and :mod:`.dxf`; :mod:`.checks` places
  it and checks each path; :mod:`.ordering` orders the paths; :mod:`.gcode` writes the program
  for a printer profile, :mod:`.profiles`; :mod:`.outputs` writes the output directory whole and
  the toolpath SVG; :mod:`.plots` draws the figures);
* :mod:`.plan` -- one target -> a planned extruder path, and the laying of fibers the job shares
  (:mod:`.targets` reads and checks a target);
* :mod:`.calibrate`, :mod:`.calibrate_bullet` -- fit the leash or the Bullet simulator to printed
  sine waves (``amorsyn calibrate extruder-path``);
* :mod:`.crosscheck` -- the two simulators compared, and the leash fitted to Bullet;
* :mod:`.command` -- the ``plan`` subcommand (argparse only, so ``amorsyn --help`` stays fast).
"""
