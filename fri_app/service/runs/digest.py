"""Digests: what makes two runs of the same trial the same (docs/service.md, "Digests are per
machine")."""
from __future__ import annotations

import hashlib
import json
from typing import Any

from fri_app.common.jsonable import to_jsonable

# Measurements of the machine, not of the trial: left out of a trial's digest.
NOT_DIGESTED = ("wall_time_s", "cpu_time_s")


def canonical(obj: Any) -> Any:
    """JSON-able form used for digests and storage (NaN → null, numpy → Python)."""
    return to_jsonable(obj)


def trial_digest(result: dict) -> str:
    """SHA-256 of everything the trial produced but how long it took: its compact JSON (NaN as
    null) in the result's own key order, which the trial builds the same way every time — the
    very text a worker writes once and the store keeps (``runs.worker.serialise_reply``)."""
    body = {k: v for k, v in result.items() if k not in NOT_DIGESTED}
    text = json.dumps(canonical(body), separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def run_settings(run: dict) -> dict:
    """What decides a run's result besides its trials: the protocol as run (its design and
    analysis settings, conditions, lesion and connectome overrides included), the seed, the
    trials per condition and fRI's version."""
    from fri_app import __version__

    return {"protocol": run["protocol"], "seed": run["seed"],
            "trials_per_condition": run["trials_per_condition"], "fri": __version__}


def run_digest(trial_digests: list[str | None], settings: dict | None = None) -> str:
    """SHA-256 of what decides the run (:func:`run_settings`) and its trial digests in
    presentation order (a missing trial counts as '-')."""
    h = hashlib.sha256()
    if settings is not None:
        h.update(json.dumps(canonical(settings), sort_keys=True, separators=(",", ":")).encode())
        h.update(b"\n")
    for d in trial_digests:
        h.update((d or "-").encode())
        h.update(b"\n")
    return h.hexdigest()
