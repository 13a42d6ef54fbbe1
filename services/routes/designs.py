"""Designs: text, reasoning, prompt, XML, picture, fitness and training curve."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response
from sqlalchemy import select

from robomorph.services.deps import ReadAuth, RowId, SessionDep
from robomorph.services.schemas import DesignDetail
from robomorph.services.views import design_fields
from robomorph.shared.db.models import DesignRow, Evaluation, Run
from robomorph.shared.errors import NotFoundError

router = APIRouter(prefix="/v1/designs", tags=["designs"], dependencies=[ReadAuth])


def _row(s, row_id: RowId) -> DesignRow:
    row = s.get(DesignRow, row_id)
    if row is None:
        raise NotFoundError(f"no design {row_id}")
    return row


@router.get("/{row_id}", response_model=DesignDetail)
def get_design(row_id: RowId, s: SessionDep) -> DesignDetail:
    row = _row(s, row_id)
    ev = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).first()
    return DesignDetail(
        **design_fields(row, ev, with_result=True),
        prompt=row.prompt,
        raw_reply=row.raw_reply,
        xml_url=f"/v1/designs/{row.id}/robot.xml" if row.design_id else None,
    )


@router.get("/{row_id}/robot.xml", response_class=Response)
def design_xml(
    row_id: RowId,
    s: SessionDep,
    self_collisions: Annotated[bool, Query()] = True,
) -> Response:
    """The MuJoCo XML of a valid design on its run's terrain (compiled on request)."""
    from robomorph.shared.compiler.design import compile_design
    from robomorph.shared.coordination.evaluation import compile_options
    from robomorph.shared.design import parse_design
    from robomorph.shared.runconfig import RunConfig

    row = _row(s, row_id)
    if not row.design_id or not row.text:
        raise NotFoundError(f"design {row_id} is not a valid design, so it has no XML")
    config = RunConfig.model_validate(s.get(Run, row.run_id).config)
    xml = compile_design(
        parse_design(row.text),
        config.terrain,
        compile_options(config, self_collisions=self_collisions),
    )
    return Response(
        xml, media_type="application/xml",
        headers={"Content-Disposition": f'attachment; filename="design-{row.id}.xml"'},
    )  # fmt: skip


@router.get("/{row_id}/picture.png", response_class=Response)
def design_picture(row_id: RowId, s: SessionDep) -> Response:
    row = _row(s, row_id)
    if row.picture is None:
        raise NotFoundError(f"design {row_id} has no picture yet")
    return Response(row.picture, media_type="image/png", headers={"Cache-Control": "max-age=3600"})


@router.get("/{row_id}/video.mp4", response_class=Response)
def design_video(row_id: RowId, s: SessionDep) -> Response:
    row = _row(s, row_id)
    if row.video is None:
        raise NotFoundError(f"design {row_id} has no video")
    media = "image/gif" if row.video[:6] in (b"GIF87a", b"GIF89a") else "video/mp4"
    return Response(row.video, media_type=media, headers={"Cache-Control": "max-age=3600"})
