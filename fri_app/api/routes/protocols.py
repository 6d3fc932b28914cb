"""Protocols: list, get, validate, create (shipped ones are read-only), and their power."""
from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Path, Query

from fri_app.api.deps import ServiceDep, SettingsDep, StoreDep, example
from fri_app.api.schemas import PowerReport, Protocol, ProtocolSummary, ProtocolValidation
from fri_app.service import protocol as protocol_mod

router = APIRouter(prefix="/api/protocols", tags=["protocols"])
# /docs's example body: the shipped quick protocol under a name of one's own
QUICK_EXAMPLE = {**protocol_mod.load("quick"), "name": "my-quick"}
ProtocolName = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[a-z0-9][a-z0-9-]{0,63}$",
                                           **example("precision-vs-power", "quick"))]
ProtocolBody = Annotated[Any, Body(description="a protocol object", openapi_examples={
    "quick": {"summary": "the shipped quick protocol, renamed", "value": {**QUICK_EXAMPLE}}})]
LOOSE = {"response_model_exclude_unset": True}
SubjectsQuery = Annotated[str, Query(max_length=40, description="group sizes: A:B[:STEP] or N,N,…",
                                     **example("4:40", "8,16,32"))]
TrialsQuery = Annotated[str, Query(max_length=80, description="other trials per condition: T,T,…",
                                   **example("", "4,16"))]
StudiesQuery = Annotated[int, Query(ge=100, le=20000, description="simulated studies per point", **example(2000))]


@router.get("", response_model=list[ProtocolSummary])
def list_protocols(store: StoreDep) -> list[dict]:
    return protocol_mod.listing(store)


@router.get("/schema", response_model=dict[str, Any])
def protocol_schema() -> dict:
    """The published JSON Schema (2020-12) every protocol is checked against (then semantic checks)."""
    return protocol_mod.schema()


@router.get("/{name}", response_model=Protocol, **LOOSE)
def get_protocol(name: ProtocolName, store: StoreDep) -> dict:
    return protocol_mod.resolve(store, name)


@router.post("/validate", response_model=ProtocolValidation, **LOOSE)
def validate_protocol(body: ProtocolBody) -> dict:
    """Check a protocol without storing it. Always 200 with ``valid`` and the message."""
    return protocol_mod.check(body)


@router.post("/power", response_model=PowerReport, **LOOSE)
def protocol_power(body: ProtocolBody, settings: SettingsDep, service: ServiceDep, subjects: SubjectsQuery = "4:40",
                   trials_per_condition: TrialsQuery = "", studies: StudiesQuery = 2000) -> dict:
    """The power of a protocol's expected findings (as ``fri power``): its virtual subjects' trials
    on the trial pool, then simulated studies. Answers when done (the trials take minutes); the
    plot is a PNG data URI. A bad protocol or grid is a 422 with the error."""
    from fri_app.service.power import parse_range
    from fri_app.service.power import protocol_power as power

    ns = parse_range(subjects, "subjects")
    others = parse_range(trials_per_condition, "trials_per_condition", 1, 200) if trials_per_condition.strip() else []
    return power(protocol_mod.validate(body), settings, None, ns, others, None, studies, trial_fn=service.trial_fn)


@router.post("", response_model=Protocol, status_code=201, **LOOSE)
def create_protocol(body: ProtocolBody, store: StoreDep) -> dict:
    """Store a new protocol under its name (409 if the name is taken, shipped names included)."""
    return protocol_mod.create(store, body)
