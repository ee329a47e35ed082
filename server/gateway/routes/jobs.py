"""Offline renders of a flight path: PNG frames, a ZIP of them and an MP4."""
from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse, Response

from ..datasets import check_id
from ..deps import JobsDep, StoreDep
from ..models import JobBody

router = APIRouter(prefix="/jobs", tags=["offline renders"])


@router.post("", status_code=201)
async def create_job(body: JobBody, jobs: JobsDep):
    return jobs.create(body)


@router.get("")
async def list_jobs(jobs: JobsDep, store: StoreDep):
    return {"jobs": [jobs.describe(j) for j in store.list_jobs()]}


@router.get("/{job_id}")
async def get_job(job_id: str, jobs: JobsDep, store: StoreDep):
    return jobs.describe(store.get_job(check_id(job_id, "job")))


@router.post("/{job_id}/cancel")
async def cancel_job(job_id: str, jobs: JobsDep):
    """Stops the job and removes its frames; it stays listed, cancelled, until it expires."""
    return await jobs.cancel(check_id(job_id, "job"))


@router.delete("/{job_id}", status_code=204)
async def delete_job(job_id: str, jobs: JobsDep):
    """Stops the job if it runs, then removes its frames, ZIP, MP4 and the job itself."""
    await jobs.delete(check_id(job_id, "job"))
    return Response(status_code=204)


@router.get("/{job_id}/frames.zip")
async def job_zip(job_id: str, jobs: JobsDep):
    return FileResponse(jobs.output(check_id(job_id, "job"), "frames.zip"),
                        media_type="application/zip", filename=f"{job_id}.zip")


@router.get("/{job_id}/video.mp4")
async def job_video(job_id: str, jobs: JobsDep):
    return FileResponse(jobs.output(check_id(job_id, "job"), "video.mp4"),
                        media_type="video/mp4", filename=f"{job_id}.mp4")
