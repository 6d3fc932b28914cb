"""The catalogue a protocol names from: ``/api/areas``, ``/api/connectomes``, ``/api/lesions``,
``/api/objects``."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from fri_app.api.deps import example
from fri_app.api.schemas import AreaRow, CatalogueEntry, CatalogueFile, ObjectCatalogue, ObjectCheck
from fri_app.service import catalogue

router = APIRouter(prefix="/api", tags=["catalogue"])
NamePath = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$",
                                     **example("default", "optic-ataxia"))]
LOOSE = {"response_model_exclude_unset": True}


@router.get("/areas", response_model=list[AreaRow])
def areas() -> list[dict]:
    """Every modelled area and hemisphere with Talairach and MNI coordinates and provenance."""
    return catalogue.areas()


@router.get("/connectomes", response_model=list[CatalogueEntry])
def connectomes() -> list[dict]:
    """Shipped connectome files (modules, areas, projections, recruitment rules)."""
    return catalogue.entries("connectomes")


@router.get("/connectomes/{name}", response_model=CatalogueFile)
def connectome(name: NamePath) -> dict:
    return catalogue.entry("connectomes", name)


@router.get("/lesions", response_model=list[CatalogueEntry])
def lesions() -> list[dict]:
    """Shipped lesions (module or projection removed, or noise on a projection)."""
    return catalogue.entries("lesions")


@router.get("/lesions/{name}", response_model=CatalogueFile)
def lesion(name: NamePath) -> dict:
    return catalogue.entry("lesions", name)


@router.get("/objects", response_model=ObjectCatalogue)
def objects() -> dict:
    """The object-spec grammar and every object the shipped protocols use."""
    return catalogue.objects()


@router.get("/objects/check", response_model=ObjectCheck, **LOOSE)
def check_object(spec: Annotated[str, Query(description="an object spec, e.g. box:60x60x120",
                                               **example("box:60x60x120"))]) -> dict:
    """Parse one object spec: ``{"valid": true}`` or the parser's message."""
    return catalogue.check_object(spec)
