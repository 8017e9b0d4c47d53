"""The FastAPI application: `create_app(settings)` wires the store and the routes."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from server.db import make_engine, make_session_factory
from server.deps import reject_undeclared_query
from server.join_limit import JoinRateLimit
from server.middleware import BodyLimit, SecurityHeaders
from server.routes import (
    clips,
    crowd,
    health,
    pages,
    participant,
    quality,
    research,
    studies,
)
from server.schemas import ErrorPublic, error_reason
from server.services.limits import JoinLimiter
from server.settings import Settings, get_settings

VERSION = "0.1.0"


def create_app(
    settings: Settings | None = None, session_factory: sessionmaker[Session] | None = None
) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(
        title="CoachLab",
        version=VERSION,
        description="Teach a simulated UR5e with feedback (COACH) and preferences (SI).",
        responses={
            400: {
                "model": ErrorPublic,
                "description": "unreadable body or Content-Length, or an unknown query parameter",
            },
            413: {"model": ErrorPublic, "description": "request body over the size limit"},
        },
    )
    app.state.settings = settings
    app.state.session_factory = session_factory or make_session_factory(make_engine(settings))
    if settings.cors_origins:  # closed unless origins are configured; bearer tokens, no cookies
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_credentials=False,
            allow_methods=["GET", "POST"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    # Refused joins are answered before the body is read or anything is routed.
    app.add_middleware(JoinRateLimit, limiter=JoinLimiter(settings))
    app.add_middleware(  # outermost
        SecurityHeaders,
        hsts_seconds=settings.hsts_seconds,
        frame_ancestors=tuple(settings.frame_ancestors),
        script_hashes=tuple(pages.import_map_hashes()),
    )

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        reasons: list[dict[str, Any]] = []
        for e in exc.errors():  # FastAPI's documented ValidationError shape, nothing more
            loc = [p if isinstance(p, int) else str(p) for p in e.get("loc", ())]
            reasons.append({"loc": loc, "msg": error_reason(e), "type": str(e.get("type"))})
        return JSONResponse({"detail": reasons}, status_code=422)

    @app.exception_handler(IntegrityError)
    async def _conflict(_: Request, exc: IntegrityError) -> JSONResponse:
        # Two concurrent writers raced for one unique row (e.g. the same answer id from two
        # sessions): the loser's transaction rolled back; a retry gets the settled answer.
        return JSONResponse(
            {"detail": "a concurrent request wrote the same record; retry to see its result"},
            status_code=409,
        )

    api = APIRouter(prefix="/api/v1", dependencies=[Depends(reject_undeclared_query)])
    api.include_router(studies.router)
    api.include_router(participant.router)
    api.include_router(crowd.router)  # decline consent, the questionnaire
    api.include_router(research.router)
    api.include_router(quality.router)
    api.include_router(clips.router)

    api.include_router(health.router)

    app.include_router(api)
    app.include_router(pages.router)
    # three.js first: in a checkout it lives in node_modules/, not under web/.
    three = pages.three_dir()
    if three is not None:
        app.mount("/static/vendor/three", StaticFiles(directory=three), name="three")
    app.mount("/static", StaticFiles(directory=pages.WEB_DIR), name="static")
    return app
