"""Dataset ingestion: files of the data directory converted into a new dataset."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ..datasets import check_id
from ..deps import IngestionsDep
from ..models import IngestionBody
from . import API

router = APIRouter(prefix="/ingestions", tags=["datasets"])


@router.post("", status_code=202)
async def create_ingestion(body: IngestionBody, response: Response, ingestions: IngestionsDep):
    """Converts files of the data directory into a new dataset (rendasunder-ingest)."""
    out = await ingestions.create(body)
    response.headers["Location"] = f"{API}/ingestions/{out['id']}"
    return out


@router.get("")
async def list_ingestions(ingestions: IngestionsDep):
    return {"ingestions": ingestions.all()}


@router.get("/{ingestion_id}")
async def get_ingestion(ingestion_id: str, ingestions: IngestionsDep):
    return ingestions.get(check_id(ingestion_id, "ingestion"))
