"""Typed contracts for what crosses a process: a trial's result (worker → service → store), the
plan inside it, and the frames a running trial streams to a live viewer.

The trial builds plain JSON-able dicts; these ``TypedDict`` s say which keys they have and what
each holds (docs/architecture.md "Trial", docs/motor.md), so a type checker sees the contract
where the dicts are built, and :func:`validate_trial_result` checks a value at run time (with
pydantic) where it leaves a process — a worker does so for every result before it sends it.

Numbers the visual brain or an estimate may fail to produce are ``float | None`` (NaN becomes
null on the way to JSON); keys present only in some trials are ``NotRequired``. The main parts
forbid keys they do not declare, so a new key is added here or it is refused.

>>> from fri_app.brain.contracts import validate_trial_result
>>> validate_trial_result({"class": "box"})  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
fri_app.brain.contracts.ContractError: trial result is not valid: class_confidence: Field required; ...
"""
from __future__ import annotations

import functools
from typing import Any, Literal, Protocol

from typing_extensions import NotRequired, TypedDict  # pydantic reads these on Python < 3.12


def with_config(config: dict):
    """pydantic's config for a TypedDict (what ``pydantic.with_config`` sets), without importing
    pydantic until something is validated: the trial's workers build results, the service checks them."""
    def decorate(cls):
        cls.__pydantic_config__ = config
        return cls
    return decorate


_CLOSED = {"extra": "forbid"}
_OPEN = {"extra": "allow"}

EventName = Literal["vision_done", "plan_chosen", "perturbed", "movement_onset", "contact", "correction",
                    "correction_lost", "visual_update", "visual_update_lost", "lift", "remembered", "done"]
Failure = Literal["out-of-reach", "cannot-see", "no-feasible-grasp", "not-planned", "not-executed", "missed",
                  "slipped", "pushed", "motor-error", "unstable-simulation"]
Grip = Literal["precision", "tripod", "power", "none (touch)"]


class ContractError(ValueError):
    """A value that breaks its contract; the message names the bad fields and what each should be."""


# ---------------------------------------------------------------------------------------------
# Parts of a result


@with_config(_CLOSED)
class ActivationSummary(TypedDict):
    """An area's or a module's activation over the trial."""

    peak: float
    mean: float


@with_config(_CLOSED)
class VisualActivation(TypedDict):
    """One visual module's work as ``fri see`` prints it (per module and hemisphere)."""

    area: str
    level: float
    peak: float
    quantities: dict[str, Any]


@with_config(_OPEN)
class Event(TypedDict):
    """Something that happened, on the simulation's clock; each kind adds its own details
    (``vision_done``: ``took_s``, ``cls``; ``contact``: ``fingers``, ``palm``; …)."""

    t_s: float
    event: EventName


@with_config(_CLOSED)
class Correction(TypedDict):
    """One correction of the grasp: the cerebellum's α and z (6.13) and what PMv applied."""

    alpha_deg: float
    z_mm: float
    applied_alpha_deg: float
    applied_z_mm: float
    extensions_mm: dict[str, float]
    missed: NotRequired[bool]
    advance_mm: NotRequired[float]
    power: NotRequired[bool]
    shift_x_mm: NotRequired[float]
    reasons: NotRequired[list[str]]
    palm_gap_mm: NotRequired[float | None]
    palm_centroid_mm: NotRequired[list[float] | None]


@with_config(_CLOSED)
class VisualUpdate(TypedDict):
    """One look at a visually perturbed object and what AIP made of it (visual_update.py): the
    grasp's change, or ``lost`` with the reason (AIP lesioned, no plan)."""

    source: Literal["visual"]
    lost: NotRequired[bool]
    reason: NotRequired[str]
    shift_mm: NotRequired[float]
    turn_deg: NotRequired[float]
    width_change_mm: NotRequired[float]
    adjusted: NotRequired[bool]
    grip: NotRequired[Grip]
    approach: NotRequired[str]
    grasp_point_mm: NotRequired[list[float]]


@with_config(_CLOSED)
class Touch(TypedDict):
    """What SI said at the last check (the grasp)."""

    palm: bool
    fingers: list[str]
    links: dict[str, dict[str, bool]] | None
    wrap_links: int | None
    palm_force_n: float


@with_config(_CLOSED)
class Reached(TypedDict):
    """A touch task's end: whether the hand felt the object, and how far the touch moved it."""

    touched: bool
    object_moved_mm: float


@with_config(_CLOSED)
class Outcome(TypedDict):
    """How the trial ended. ``success`` is None for ``view`` and plan-only trials."""

    success: bool | None
    failure: Failure | None
    corrections: list[Correction]
    lifted_mm: float
    visual_updates: NotRequired[list[VisualUpdate]]
    detail: NotRequired[str | None]
    looked_only: NotRequired[bool]
    planned_only: NotRequired[bool]
    touch: NotRequired[Touch]
    reached: NotRequired[Reached]
    final_extensions_mm: NotRequired[dict[str, float]]


@with_config(_OPEN)
class Candidate(TypedDict):
    """AIP's chosen grasp in the world frame (mm, unit vectors), with its scores (§6.2.2)."""

    grip: Literal["pad", "tripod", "palm"]
    approach: str
    approach_dir: list[float]
    opposition_dir: list[float]
    grasp_point_mm: list[float]
    width_mm: float
    spread_rad: float
    scores: dict[str, float]
    total: float


@with_config(_CLOSED)
class PlanEstimate(TypedDict):
    """The object as AIP planned for it (world mm, deg)."""

    kind: str | None
    position_mm: list[float]
    yaw_deg: float | None
    size_mm: list[float | None]
    cip_position_mm: NotRequired[list[float]]
    located_by: NotRequired[str]
    size_rescaled_by: NotRequired[float]


@with_config(_CLOSED)
class Program(TypedDict):
    """PMv's program as the plan keeps it: the via-posture and the final hand position (mm)."""

    via_mm: list[float]
    final_mm: list[float]


@with_config(_CLOSED)
class Plan(TypedDict):
    """The chosen grasp and how it was chosen (docs/motor.md); ``program`` once PMv made one."""

    grip: Grip
    approach: str
    spread_rad: float
    dominance: str | None
    chosen: Candidate
    chosen_index: int | None
    candidates: int
    criteria: list[str]
    style: dict[str, Any]
    size_repaired: bool
    fallback: str | None
    shape_detail: bool
    touch_only: NotRequired[bool]
    estimate: PlanEstimate
    work: float
    program: NotRequired[Program]


@with_config(_CLOSED)
class RobotSeries(TypedDict):
    """The robot's state at each sample (for the record, not the brain)."""

    hand_mm: list[list[float]]
    extensions_mm: dict[str, list[float]]
    object_lift_mm: list[float | None]


@with_config(_CLOSED)
class Synaptic(TypedDict):
    """One population's synaptic activity per sample: excitatory and inhibitory input, mean rate."""

    exc: list[float]
    inh: list[float]
    local: list[float]


@with_config(_CLOSED)
class TimeSeries(TypedDict):
    """Signals sampled every ``record_dt_s`` of simulated time: by area key (the sum of its
    populations' signals over the area's reference), by population (``aip_L``: exc + inh + local)
    and each population's synaptic activity."""

    t_s: list[float]
    areas: dict[str, list[float]]
    modules: dict[str, list[float]]
    robot: RobotSeries
    synaptic: NotRequired[dict[str, Synaptic]]


@with_config(_CLOSED)
class Trajectory(TypedDict):
    """Every named geom's pose ``[x, y, z, qw, qx, qy, qz]`` (world, metres) at each sample."""

    t_s: list[float]
    geoms: dict[str, list[list[float]]]


@with_config(_CLOSED)
class Truth(TypedDict):
    """The object and its placement, for scoring (the brain never sees it)."""

    kind: str
    size_mm: list[float]
    distance_mm: float
    slant_deg: float
    view_deg: float
    pose: list[float]
    farther_mm: NotRequired[float]


@with_config(_CLOSED)
class Recruitment(TypedDict):
    """A module's first gather: whose outputs it received, each source's signed synaptic input,
    their excitatory and inhibitory sums against its threshold, who inhibited it, and why not."""

    inputs: list[str]
    contributions: dict[str, float]
    exc: float
    inh: float
    threshold: float
    inhibited_by: list[str]
    recruited: bool
    reason: str | None


@with_config(_CLOSED)
class Memory(TypedDict):
    """What AIP told LOC about the grasp (AIP → LOC, §4.3.4)."""

    identity: str | None
    grip: str | None
    success: bool | None
    corrections: int


# "class" is a keyword: the functional form. Everything `fri see` prints comes first; a trial
# whose simulation failed before vision has None there.
TrialResult = TypedDict("TrialResult", {
    "class": str | None,
    "class_confidence": dict[str, float | None] | None,
    "identity": str | None,
    "distance_mm": float | None,
    "slant_deg": dict[str, float | None] | None,
    "slant_outliers": list[int] | None,
    "size_mm": list[float | None] | None,
    "sos": float | None,
    "aos": float | None,
    "seen": bool | None,
    "reason": str | None,
    "class_rule": str | None,
    "identity_confidence": float | None,
    "knowledge": dict[str, Any] | None,
    "nearness": float | None,
    "vergence_rad": float | None,
    "slant_best_deg": float | None,
    "object_estimate": dict[str, Any] | None,
    "corners_matched": list[str] | None,
    "truth": Truth,
    "visual_activations": dict[str, VisualActivation],
    "cannot_see": NotRequired[str | None],
    "plan": Plan | None,
    "outcome": Outcome,
    "duration_sim_s": float,
    "activations": dict[str, ActivationSummary],
    "module_activations": dict[str, ActivationSummary],
    "timeseries": TimeSeries,
    "events": list[Event],
    "trajectory": Trajectory,
    "connectome": str,
    "lesion": str | None,
    "recruitment": dict[str, Recruitment],
    "memory": Memory | None,
    # Not deterministic: the service's digest leaves both out.
    "wall_time_s": float,
    "cpu_time_s": float,
})
TrialResult = with_config(_CLOSED)(TrialResult)
TrialResult.__doc__ = "One closed-loop trial's result (docs/architecture.md \"Trial\")."

# Keys of a result that differ between runs of the same inputs (the digest leaves them out).
TIMING_KEYS = ("wall_time_s", "cpu_time_s")


# ---------------------------------------------------------------------------------------------
# Live frames


@with_config(_CLOSED)
class LiveFrame(TypedDict):
    """The newest sample of a running trial, for a live viewer. ``key`` marks a sample a viewer
    should not miss: the first after the visual brain reported (its levels are only known then;
    the samples taken while it worked are filled in afterwards, in the stored series)."""

    t_s: float
    areas: dict[str, float]
    geoms: dict[str, list[float]]
    key: bool
    contacts: list[Event]


class FrameSink(Protocol):
    """Called with each sample while a trial runs; it keeps or drops the frame and must be
    quick. An optional ``ended()`` is called once when the simulation is over (no sample comes
    after), before the result is built. Nothing in a trial's result depends on a sink."""

    def __call__(self, frame: LiveFrame) -> None: ...


# ---------------------------------------------------------------------------------------------
# Validation


@functools.cache
def _adapter(kind: Any) -> Any:
    from pydantic import TypeAdapter

    return TypeAdapter(kind)


def warm_validators() -> None:
    """Build the trial result's validator now (pydantic's import and its schema, ~0.1 CPU s), in a
    process that validates results later: a trial worker's fork server does it once for all."""
    _adapter(TrialResult)


def _validate(kind: Any, obj: Any, what: str) -> Any:
    from pydantic import ValidationError

    try:
        _adapter(kind).validate_python(obj)
    except ValidationError as exc:
        raise ContractError(f"{what} is not valid: {_describe(exc)}") from None
    return obj


def _describe(exc: Any, shown: int = 4) -> str:
    """The first few errors, each as ``field.path: what was wrong (got …)``."""
    parts = []
    for err in exc.errors()[:shown]:
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"]).lstrip(".") or "(top)"
        got = "" if err["type"] == "missing" else f" (got {_short(err.get('input'))})"
        parts.append(f"{where}: {err['msg']}{got}")
    more = exc.error_count() - shown
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def validate_trial_result(obj: Any) -> TrialResult:
    """Check a trial's result against :class:`TrialResult` and return it unchanged.

    Raises :class:`ContractError` naming the bad fields, e.g. ``trial result is not valid:
    outcome.lifted_mm: Input should be a valid number (got 'high')``.
    """
    return _validate(TrialResult, obj, "trial result")


def validate_plan(obj: Any) -> Plan:
    """Check a plan against :class:`Plan` and return it unchanged (or raise :class:`ContractError`)."""
    return _validate(Plan, obj, "plan")


def validate_live_frame(obj: Any) -> LiveFrame:
    """Check a live frame against :class:`LiveFrame` and return it unchanged."""
    return _validate(LiveFrame, obj, "live frame")
