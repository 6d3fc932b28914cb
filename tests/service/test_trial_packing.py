"""A trial's result crosses from its worker to the store serialised once (runs.worker.serialise_reply):
the packed bytes are the result, the digest is the one the service has always computed of it,
and the contract is checked before anything is sent. Controlled inputs: no MuJoCo here."""
import math

import numpy as np

from fri_app.service.runs.batch import TrialWriter
from fri_app.service.runs.digest import canonical, trial_digest
from fri_app.service.runs.worker import canonical_json, serialise_reply
from fri_app.service.store import Store, unpack


def _result(**extra):
    """A result that keeps the trial contract (the service tests' tiny trial), with ``extra``."""
    from fri_app.brain.trial import TrialInputs
    from tests.service_helpers import tiny_trial

    inputs = TrialInputs(object="box:60x60x120", distance_mm=600.0, slant_deg=30.0, view_deg=30.0, seed=3)
    return dict(tiny_trial(inputs), **extra)


def test_packed_bytes_are_the_result_and_its_digest_is_trial_digest():
    res = _result(wall_time_s=0.5, cpu_time_s=0.4)
    reply = serialise_reply(res)
    assert reply["ok"], reply.get("error")
    assert unpack(reply["packed"]) == canonical(res)
    assert reply["digest"] == trial_digest(res) == trial_digest(unpack(reply["packed"]))
    # the timings are kept but not digested
    assert reply["digest"] == serialise_reply(dict(res, wall_time_s=9.0, cpu_time_s=9.0))["digest"]
    assert reply["wall_time_s"] == 0.5 and reply["outcome"]["success"] == res["outcome"]["success"]
    assert reply["replay"]["timeseries"]["t_s"] == res["timeseries"]["t_s"]


def test_numpy_values_and_nan_are_written_as_canonical_does():
    res = _result(wall_time_s=np.float32(0.25), cpu_time_s=0.1)
    res["truth"] = dict(res["truth"], size_mm=np.array([60.0, 60.0, 120.0]))
    res["distance_mm"] = np.float64("nan")  # the visual brain found no distance
    reply = serialise_reply(res)
    assert reply["ok"], reply.get("error")
    back = unpack(reply["packed"])
    assert back["truth"]["size_mm"] == [60.0, 60.0, 120.0] and back["distance_mm"] is None
    assert back == canonical(res) and reply["digest"] == trial_digest(res)
    assert canonical_json({"a": [1.5, math.inf]}) == '{"a":[1.5,null]}'


def test_a_result_breaking_the_contract_fails_in_the_worker():
    res = _result()
    res["outcome"] = dict(res["outcome"], lifted_mm="high")
    reply = serialise_reply(res)
    assert not reply["ok"] and "lifted_mm" in reply["error"]


def test_the_writer_commits_in_order_and_raises_a_failed_write_in_the_callers_thread(tmp_path):
    store = Store(tmp_path)
    from fri_app.service import protocol

    proto = protocol.load("quick")
    run_id = store.create_run(proto, 1, 1, 2)
    seen = []
    writer = TrialWriter(store, lambda trial, result: seen.append((trial["index"], result)))
    reply = serialise_reply(_result(wall_time_s=0.1, cpu_time_s=0.1))
    for i in range(2):
        writer.put(run_id, {"index": i, "condition": "c", "repetition": i, "inputs": {}}, "done",
                   reply["packed"], reply["outcome"], reply["digest"], reply["wall_time_s"], result={"i": i})
    writer.close()
    writer.check()
    assert [i for i, _ in seen] == [0, 1]
    assert store.trial_digests(run_id) == [reply["digest"]] * 2
    assert store.trial(run_id, 1)["result"] == unpack(reply["packed"])

    bad = TrialWriter(store, None)  # a trial of a run the store does not hold: the write fails
    bad.put("0" * 12, {"index": 0, "condition": "c", "repetition": 0, "inputs": {}}, "done",
            reply["packed"], reply["outcome"], reply["digest"], 0.1)
    bad.close()
    try:
        bad.check()
    except Exception as exc:  # noqa: BLE001 — the store's own error, whatever its class
        assert "FOREIGN KEY" in str(exc).upper() or "foreign" in str(exc).lower()
    else:
        raise AssertionError("a failed write was not raised")
