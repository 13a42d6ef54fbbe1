"""GPU and generate workers as the coordinator sees them."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from robomorph.services.deps import ReadAuth, SessionDep
from robomorph.services.schemas import WorkerPublic
from robomorph.services.views import worker_public
from robomorph.shared.db.models import Worker

router = APIRouter(prefix="/v1/workers", tags=["workers"], dependencies=[ReadAuth])


@router.get("", response_model=list[WorkerPublic])
def list_workers(s: SessionDep) -> list[WorkerPublic]:
    return [worker_public(s, w) for w in s.scalars(select(Worker).order_by(Worker.name)).all()]
