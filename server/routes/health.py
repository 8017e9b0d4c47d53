"""Health: answers 200 only while the store accepts writes, 503 with the reason if not."""

from __future__ import annotations

from fastapi import APIRouter, Request, status
from fastapi.responses import JSONResponse

from server.deps import SettingsDep
from server.schemas import ErrorPublic, HealthPublic
from server.services.health import store_refusal

router = APIRouter(tags=["meta"])


@router.get(
    "/health",
    response_model=HealthPublic,
    responses={
        503: {
            "model": ErrorPublic,
            "description": "the store refused a write (read-only file or mount, read-only "
            "transaction, standby, unreachable): answers would fail",
        }
    },
)
def health(request: Request, settings: SettingsDep) -> HealthPublic | JSONResponse:
    """A cheap write probe (one row set to itself, rolled back): a server whose database
    cannot take an answer is not healthy, even though it can still read. A refusal drops
    the pooled connections and probes again on a fresh one (`server.services.health`),
    so storage that came back reads healthy, and answers go through, without a restart."""
    refused = store_refusal(request.app.state.session_factory)
    if refused is not None:
        return JSONResponse(
            {"detail": f"the store refused a write ({refused}); answers would fail"},
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
        )
    return HealthPublic(
        status="ok", database=settings.database_url.split(":")[0], version=request.app.version
    )
