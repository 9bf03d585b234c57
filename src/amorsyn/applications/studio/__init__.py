"""The studio: ``amorsyn serve``, a local web page on which a person moves a goal and sees the
synthesized design at once, for the soft robot, fiber planning and the ball toy, with the JSON API
under it (:mod:`.app`). The numeric work is :mod:`.engine` and :mod:`.fiber`; the boundary checks
:mod:`.validation`; the page itself ``static/`` (plain JavaScript and canvas, no network access).

Needs the ``studio`` extra: ``pip install "amorsyn[studio]"`` (Starlette and uvicorn).
"""
