"""``GET /api/health`` — the server is up, which store and executor it uses, what it found at start,
and whether runs can go: the dispatcher alive, the pool, the store writable, the disk not full
(``degraded`` with the reasons when any fails)."""
from __future__ import annotations

import shutil

from fastapi import APIRouter

import fri_app
from fri_app.api.deps import ResultsDep, ServiceDep, SettingsDep, StoreDep
from fri_app.api.schemas import Health, StoreIntegrity
from fri_app.service.store import wal_at_claim

router = APIRouter(prefix="/api/health", tags=["health"])


@router.get("", response_model=Health)
def health(store: StoreDep, service: ServiceDep, settings: SettingsDep, results: ResultsDep) -> Health:
    runs = service.health()
    problems = []
    if not runs["dispatcher_alive"]:
        problems.append(f"the run dispatcher is not running ({runs['last_dispatcher_error']})")
    if runs["unsaved_ends"]:
        problems.append(f"runs ended but not yet saved in the store: {', '.join(runs['unsaved_ends'])}")
    write_error = store.full or store.writable()
    if write_error:
        problems.append(f"the store is not writable: {write_error}")
    free_mb = shutil.disk_usage(store.data_dir).free / 1e6
    if free_mb < settings.min_free_disk_mb:
        problems.append(f"{free_mb:.0f} MB free on the data disk (below {settings.min_free_disk_mb:g} MB)")
    size_mb = store.size_bytes() / 1e6
    checks = {**runs, "store_writable": write_error is None, "free_disk_mb": round(free_mb, 1),
              "store_mb": round(size_mb, 1), "max_store_mb": settings.max_store_mb,
              "retention": store.retention_rule() or None, "retention_deleted": len(store.retention_deleted),
              "analysis_process": (results.analysis_process.health() if results.analysis_process is not None
                                   else None)}
    return Health(
        status="degraded" if problems else "ok", problems=problems, checks=checks,
        version=fri_app.__version__, store=str(store.path.name),
        journal_mode=store.journal_mode(), executor=service.executor_info(),
        queue_length=service.queue_length(), max_queue=service.max_queue,
        interrupted_at_start=service.interrupted_at_start,
        store_integrity=StoreIntegrity(**(wal_at_claim(store.data_dir) or {})),
    )
