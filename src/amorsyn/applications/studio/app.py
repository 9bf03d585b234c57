"""The studio's ASGI app (Starlette): the page, its static files and the JSON API under it.

Endpoints (``docs/studio-api.md`` has the schema of each):

* ``GET /`` the page; ``GET /static/...`` its script and style, shipped in the package;
* ``GET /api/status``: whether the models are loaded; ``GET /api/models``: the shipped models;
  ``GET /api/printers``: the shipped printer profiles;
* ``POST /api/synthesize`` ``{model, goals, refine_steps?}`` -> designs;
* ``POST /api/simulate`` ``{model, designs}`` -> true realizations;
* ``POST /api/plan`` ``{points | file: {name, text}, units?, material?, printer?}`` -> planned
  fiber path, its CSV and G-code (for a shipped printer profile when ``printer`` names one);
* ``POST /api/soft-robot`` ``{target, obstacle, mode?, refine_steps?, budget_sims?, budget_seconds?}`` and
  ``GET /api/soft-robot/mesh``: the soft-robot tab;
* ``POST /api/ballistic`` ``{distance}``: both launch angles and their flights.

In front of them :class:`.guard.LoopbackGuard` refuses foreign ``Host`` headers, cross-site POSTs
and bodies that are not JSON. Every refusal is a 4xx with ``{"error": message}``; an unexpected failure is a 500 with a
one-line message, never a traceback. Numeric work runs on worker threads, at most
:data:`.engine.WORKERS` simulations or plans at a time, and quick answers (one network pass, the
ball) on threads of their own, so the event loop keeps answering and a slow request does not hold
up a quick one.
"""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import Callable, Iterable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import anyio.to_thread
import numpy as np
import orjson
from anyio import CapacityLimiter
from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import ClientDisconnect, Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from ..printing.profiles import shipped_profiles
from . import validation as v
from .engine import LIGHT_WORKERS, WORKERS, Engine, VerifyBudget
from .fiber import describe_printers, load_printer, plan_points, read_upload
from .guard import LoopbackGuard

STATIC = Path(__file__).parent / "static"
MATERIALS = ("carbon-fiber", "kevlar")
UNITS = ("mm", "cm", "in", "unit")
MODES = ("encoder", "refine", "verify")

log = logging.getLogger("amorsyn.studio")


class Answer(JSONResponse):
    """A JSON response written by orjson: a plan's answer (thousands of coordinates) in a tenth of
    a millisecond instead of two with the standard library, the same numbers (shortest round-trip
    floats)."""

    def render(self, content: Any) -> bytes:
        return orjson.dumps(content, option=orjson.OPT_SERIALIZE_NUMPY)  # NumPy scalars too


async def read_body(request: Request) -> dict[str, Any]:
    """The JSON body, refused with a 413 as soon as it passes :data:`.validation.MAX_BODY_BYTES`."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > v.MAX_BODY_BYTES:
        raise v.RequestError(f"the request body has {declared} bytes; at most {v.MAX_BODY_BYTES}", 413)
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > v.MAX_BODY_BYTES:
            raise v.RequestError(f"the request body exceeds {v.MAX_BODY_BYTES} bytes", 413)
    return v.parse_json(bytes(body))


def verify_budget(data: dict[str, Any], mode: str) -> VerifyBudget | None:
    """The verification budget a soft-robot request asks for, within the server's limits."""
    if mode != "verify":
        for name in ("budget_sims", "budget_seconds"):
            if data.get(name) is not None:
                raise v.RequestError(f"field {name!r} applies in mode 'verify' only")
        return None
    default = VerifyBudget()
    return VerifyBudget(
        v.count(data, "budget_sims", v.MAX_VERIFY_SIMULATIONS, default.simulations, low=1),
        v.number(data, "budget_seconds", v.MIN_VERIFY_SECONDS, v.MAX_VERIFY_SECONDS, default.seconds),
    )


def create_app(engine: Engine | None = None, *, warm: bool = True, hosts: Iterable[str] = ()) -> Starlette:
    """The studio app; ``warm`` loads the models on a background thread at start-up; ``hosts``:
    names the ``Host`` header may carry besides the loopback ones (:class:`.guard.LoopbackGuard`)."""
    engine = engine or Engine()
    heavy, light = CapacityLimiter(WORKERS), CapacityLimiter(LIGHT_WORKERS)

    async def run(function: Callable[..., Any], *args: Any, quick: bool = False) -> Any:
        limiter = light if quick else heavy
        return await anyio.to_thread.run_sync(functools.partial(function, *args), limiter=limiter)

    def endpoint(handler: Callable[[Request], Any]) -> Callable[[Request], Any]:
        @functools.wraps(handler)
        async def wrapped(request: Request) -> Response:
            try:
                return Answer(await handler(request))
            except v.RequestError as e:
                return Answer({"error": str(e)}, status_code=e.status)
            except ClientDisconnect:
                return Response(status_code=499)
            except Exception as e:  # a defect: logged with its traceback, answered in one line
                log.exception("studio: %s failed", request.url.path)
                return Answer({"error": f"internal error: {type(e).__name__}"}, status_code=500)

        return wrapped

    async def status(request: Request) -> dict[str, Any]:
        return {"ready": engine.ready.is_set(), "models": engine.model_names()}

    async def models(request: Request) -> dict[str, Any]:
        return {"models": await run(engine.describe)}

    async def printers(request: Request) -> dict[str, Any]:

        return {"printers": await run(describe_printers, quick=True)}

    # Each request hands its work to a worker thread once (the model's look-up, the checks that
    # need its shapes, the numbers): every hop between threads waits for a core on a busy machine.
    async def synthesize(request: Request) -> dict[str, Any]:
        data = await read_body(request)
        name = v.choice(data, "model", engine.model_names())
        goals = v.field(data, "goals", list)
        steps = v.count(data, "refine_steps", v.MAX_REFINE_STEPS)

        def answer() -> dict[str, Any]:
            shape = tuple(engine.model(name).problem.goal_shape)
            return engine.synthesize(name, v.array({"goals": goals}, "goals", shape, v.MAX_BATCH), steps)

        return await run(answer, quick=steps == 0)

    async def simulate(request: Request) -> dict[str, Any]:
        data = await read_body(request)
        name = v.choice(data, "model", engine.model_names())

        def answer() -> dict[str, Any]:
            shape = tuple(engine.model(name).problem.design_shape)
            return engine.simulate(name, v.array(data, "designs", shape, v.MAX_BATCH))

        return await run(answer)

    async def plan(request: Request) -> dict[str, Any]:

        data = await read_body(request)
        material = v.choice(data, "material", MATERIALS, "carbon-fiber")
        units = v.choice(data, "units", UNITS, "mm")
        printer_name = data.get("printer")
        if printer_name is not None:
            printer_name = v.choice(data, "printer", shipped_profiles())
            if data.get("feed_rate") is not None:
                raise v.RequestError("field 'feed_rate' is the printer profile's print_speed when 'printer' is given")
        feed_rate = v.number(data, "feed_rate", 1.0, 100_000.0, 360.0 if units != "in" else 360.0 / 25.4)
        if "file" in data:
            upload = v.field(data, "file", dict)
            target = functools.partial(read_upload, v.field(upload, "name", str), v.field(upload, "text", str))
        else:
            target = functools.partial(np.asarray, v.array(data, "points", (2,), v.MAX_POINTS))

        def answer() -> dict[str, Any]:
            printer = None if printer_name is None else load_printer(printer_name)
            entry = engine.model(f"extruder-path-{material}")
            return {"material": material, **plan_points(entry, target(), units, feed_rate, printer)}

        return await run(answer)

    async def soft_robot(request: Request) -> dict[str, Any]:
        data = await read_body(request)
        target = v.point(data, "target", v.SOFT_ROBOT_AREA)
        obstacle = v.point(data, "obstacle", v.SOFT_ROBOT_AREA)
        mode = v.choice(data, "mode", MODES, "encoder")
        steps = v.count(data, "refine_steps", v.MAX_REFINE_STEPS, 10 if mode == "refine" else 0)
        if mode == "refine" and steps == 0:
            raise v.RequestError("mode 'refine' needs refine_steps >= 1")
        budget = verify_budget(data, mode)
        model = v.choice(data, "model", engine.model_names(), "soft-robot")
        return await run(engine.soft_robot, target, obstacle, mode, steps, model, budget)

    async def soft_robot_mesh(request: Request) -> dict[str, Any]:
        return await run(engine.soft_robot_mesh, quick=True)

    async def ballistic(request: Request) -> dict[str, Any]:
        data = await read_body(request)
        return await run(engine.ballistic, v.number(data, "distance", 0.0, 1e6), quick=True)

    async def page(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    async def favicon(request: Request) -> Response:
        return FileResponse(STATIC / "favicon.svg", media_type="image/svg+xml")

    @asynccontextmanager
    async def lifespan(app: Starlette):
        if warm:
            threading.Thread(target=engine.warm_up, name="amorsyn-studio-warm-up", daemon=True).start()
        yield

    routes = [
        Route("/", page),
        Route("/favicon.ico", favicon),
        Route("/api/status", endpoint(status)),
        Route("/api/models", endpoint(models)),
        Route("/api/printers", endpoint(printers)),
        Route("/api/synthesize", endpoint(synthesize), methods=["POST"]),
        Route("/api/simulate", endpoint(simulate), methods=["POST"]),
        Route("/api/plan", endpoint(plan), methods=["POST"]),
        Route("/api/soft-robot", endpoint(soft_robot), methods=["POST"]),
        Route("/api/soft-robot/mesh", endpoint(soft_robot_mesh)),
        Route("/api/ballistic", endpoint(ballistic), methods=["POST"]),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]

    async def http_error(request: Request, exc: Exception) -> Response:
        status = exc.status_code if isinstance(exc, HTTPException) else 500
        detail = exc.detail if isinstance(exc, HTTPException) else "internal error"
        return Answer({"error": f"{request.url.path}: {detail}"}, status_code=status)

    app = Starlette(
        routes=routes,
        lifespan=lifespan,
        exception_handlers={HTTPException: http_error},
        middleware=[Middleware(LoopbackGuard, hosts=hosts)],
    )
    app.state.engine = engine
    return app
