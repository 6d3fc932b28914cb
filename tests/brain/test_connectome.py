"""Connectome and lesion files: loading, validation messages that name the bad entry, recruitment."""
import json

import numpy as np
import pytest

from fri_app.brain.circuit import Circuit, add_noise
from fri_app.brain.connectome import (
    ConnectomeError,
    list_connectomes,
    list_lesions,
    load_connectome,
    load_lesion,
)
from fri_app.common.errors import UserError


def _default_doc():
    return load_connectome("default").to_dict()


def test_shipped_connectomes_and_lesions_load():
    names = {c["name"] for c in list_connectomes()}
    assert {"default", "no-v4-cip"} <= names
    lesions = {entry["name"] for entry in list_lesions()}
    assert {"optic-ataxia", "visual-agnosia", "tms-aip"} <= lesions
    default = load_connectome("default")
    other = load_connectome("no-v4-cip")
    assert default.has_projection("v4", "cip") and not other.has_projection("v4", "cip")
    diff = set(p.label for p in default.projections) ^ set(p.label for p in other.projections)
    assert diff == {"v4->cip (excitatory 0.2)"}
    assert "CB_R" in default.area_keys() and "AIP_L" in default.area_keys()


def test_round_trip_through_a_file(tmp_path):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(_default_doc()))
    assert load_connectome(str(path)).to_dict() == _default_doc()


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda d: d["projections"].append({"from": "v1", "to": "v9", "weight": 0.5, "sign": "excitatory"}),
         "projections[33]: unknown module 'v9' in 'to'"),
        (lambda d: d["projections"][0].update(sign="exciting"), "projections[0].sign: unknown sign 'exciting'"),
        (lambda d: d["projections"][0].update(weight=-1), "projections[0].weight"),
        (lambda d: d["projections"][0].pop("weight"), "projections[0]: 'weight' is required"),
        (lambda d: d["modules"]["aip"].update(area="AIPX"), "modules.aip.area: unknown area 'AIPX'"),
        (lambda d: d["modules"]["cb"].update(hemispheres=["X"]), "modules.cb.hemisphere"),
        (lambda d: d["modules"]["aip"]["recruit"].update(threshold=-1), "modules.aip.recruit.threshold"),
        (lambda d: d["modules"]["m1"].update(hemisphere_gain={"L": 1.0, "R": 1.5}), "modules.m1.hemisphere_gain"),
        (lambda d: d["modules"]["cb"].update(hemisphere_gain={"L": 0.5}), "'L' is not one of its hemispheres"),
        (lambda d: d["projections"][0].update(when={"field": "x", "above": 1}), "projections[0]: only inhibitory"),
        (lambda d: d.update(extra=1), "unknown key 'extra'"),
        (lambda d: d["projections"].append(dict(d["projections"][0])), "projections[33]: duplicate projection v1->v3"),
        # what is allowed, said with what was wrong
        (lambda d: d["projections"][0].update(sign="exciting"), "(allowed: excitatory, inhibitory)"),
        (lambda d: d["modules"]["aip"].update(colour="red"), "modules.aip: unknown key 'colour' (allowed: area, "),
        (lambda d: d["projections"][15].update(when={"field": "reach_mm"}),
         "projections[15].when: a condition is {\"field\": F} and exactly one of above, below, equals, is_true"),
        (lambda d: d["projections"][15]["when"].update(above="far"), "projections[15].when.above: must be a number"),
        (lambda d: d.update(modules={}), "modules: must be a non-empty object"),
    ],
)
def test_bad_connectome_names_the_entry(edit, needle):
    doc = _default_doc()
    edit(doc)
    with pytest.raises(ConnectomeError) as err:
        load_connectome(doc)
    assert needle in str(err.value)
    assert isinstance(err.value, UserError)


def test_bad_files_and_lesions_name_the_entry(tmp_path):
    with pytest.raises(ConnectomeError, match="no such file or shipped name"):
        load_connectome("nope")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConnectomeError, match="bad.json: not valid JSON"):
        load_connectome(str(bad))
    c = load_connectome("default")
    with pytest.raises(ConnectomeError, match=r"remove_modules\[1\]: unknown module 'v7'"):
        load_lesion({"name": "x", "remove_modules": ["v4", "v7"]}, c)
    with pytest.raises(ConnectomeError, match=r"noise\[0\].sigma: must be a number"):
        load_lesion({"noise": [{"from": "cip", "to": "aip", "sigma": -1}]}, c)
    no_such = r"remove_projections\[0\]: the connectome 'default' has no projection v1->aip"
    with pytest.raises(ConnectomeError, match=no_such):
        load_lesion({"remove_projections": [{"from": "v1", "to": "aip"}]}, c)
    with pytest.raises(ConnectomeError, match="window_s"):
        load_lesion({"remove_modules": ["aip"], "window_s": [2, 1]}, c)


def test_recruitment_is_summed_input_against_the_threshold_with_inhibition_and_carries():
    circuit = Circuit(load_connectome("default"))
    circuit.deliver("cip", {"estimate": 1})
    circuit.deliver("lip", {"distance_mm": 600, "reach_mm": 700})
    circuit.deliver("pfc", {"looking": True})  # "view": PFC says nothing AIP's projection carries
    circuit.rates.update(cip_L=0.2, lip_L=0.1, pfc_L=0.5)
    g = circuit.gather("aip")
    # 0.3·0.2 + 0.2·0.1 = 0.08 < 0.15: PFC's rate does not count while it holds no goal
    assert g.synaptic.exc == pytest.approx(0.08) and not g.recruited and "below its threshold" in g.reason
    assert "pfc" not in g.synaptic.contributions
    circuit.deliver("pfc", {"looking": True, "goal": {"shape_detail": True}})
    g = circuit.gather("aip")
    assert g.recruited and g.synaptic.exc == pytest.approx(0.08 + 0.3 * 0.5)
    assert set(g.inputs) == {"cip", "lip", "pfc"} and set(g.inputs["pfc"]) == {"goal"}  # carries filters
    # Out of reach: LIP's inhibitory projection fires, 3·0.1 = 0.3 against 0.23.
    circuit.deliver("lip", {"distance_mm": 1300, "reach_mm": 1200})
    g = circuit.gather("aip")
    assert not g.recruited and g.inhibited_by == ["lip"] and g.synaptic.inh == pytest.approx(0.3)
    # Inhibition costs activity: the inhibited population's synaptic input is not zero.
    assert g.synaptic.exc + g.synaptic.inh > 0.5
    # Lowering a projection's weight below the threshold stops a module.
    doc = _default_doc()
    for p in doc["projections"]:
        if p["to"] == "sos":
            p["weight"] = 0.01
    weak = Circuit(load_connectome(doc))
    weak.rates.update(cip_L=1.0, aip_L=1.0)
    circuit.rates.update(cip_L=0.1)  # 0.6·0.1 < 0.1
    assert circuit.gather("sos").recruited is False
    circuit.rates.update(cip_L=1.0)
    assert circuit.gather("sos").recruited
    assert not weak.gather("sos").recruited


def test_hemisphere_gain_gives_the_ipsilateral_population_a_weak_share():
    circuit = Circuit(load_connectome("default"))
    circuit.rates.update(pmv_L=0.8)
    left, right = circuit.synaptic("m1", "L"), circuit.synaptic("m1", "R")
    assert left.exc == pytest.approx(0.6 * 0.8) and right.exc == pytest.approx(0.15 * 0.6 * 0.8)


def test_a_subjects_input_gain_scales_every_projection_into_the_module():
    plain = Circuit(load_connectome("default"))
    gained = Circuit(load_connectome("default"), input_gains={"aip": 1.5, "m1": 0.5})
    for c in (plain, gained):
        c.deliver("cip", {"estimate": 1})
        c.deliver("lip", {"distance_mm": 1300, "reach_mm": 1200})  # out of reach: LIP inhibits
        c.rates.update(cip_L=0.2, lip_L=0.1, pmv_L=0.8)
    a, b = plain.synaptic("aip", "L"), gained.synaptic("aip", "L")
    assert b.exc == pytest.approx(1.5 * a.exc) and b.inh == pytest.approx(1.5 * a.inh) and a.inh > 0
    assert gained.synaptic("m1", "L").exc == pytest.approx(0.5 * plain.synaptic("m1", "L").exc)
    # a gain changes recruitment, not only the signal: 0.08 is below AIP's threshold 0.15,
    # 2 x 0.08 = 0.16 is above
    weak, strong = Circuit(load_connectome("default")), Circuit(load_connectome("default"), input_gains={"aip": 2.0})
    for c in (weak, strong):
        c.deliver("cip", {"estimate": 1})
        c.deliver("lip", {"distance_mm": 600, "reach_mm": 700})
        c.rates.update(cip_L=0.2, lip_L=0.1)
    assert not weak.gather("aip").recruited and strong.gather("aip").recruited
    assert plain.synaptic("cip", "L").exc == pytest.approx(gained.synaptic("cip", "L").exc)  # no gain given: 1


def test_lesions_remove_add_noise_and_time_windows():
    c = load_connectome("default")
    agnosia = Circuit(c, load_lesion("visual-agnosia", c))
    assert not agnosia.present("v4") and not agnosia.present("loc") and agnosia.present("cip")
    tms = Circuit(c, load_lesion("tms-aip", c))
    assert tms.present("aip", 5.0)  # the window opens at movement onset
    tms.mark_event("movement_onset", 4.0)
    assert not tms.present("aip", 5.0) and tms.present("aip", 30.0)
    ataxia = Circuit(c, load_lesion("optic-ataxia", c), rng=np.random.default_rng(3))
    ataxia.deliver("cip", {"estimate": {"position_mm": [500.0, 0.0, 60.0], "kind": "box"}, "level": 0.5})
    g = ataxia.gather("aip")
    est = g.inputs["cip"]["estimate"]
    assert est["kind"] == "box" and est["position_mm"] != [500.0, 0.0, 60.0]
    assert g.inputs["cip"]["level"] == 0.5  # only the listed fields are noisy


def test_noise_is_gaussian_of_the_given_size():
    rng = np.random.default_rng(0)
    values = [add_noise({"x": 0.0, "k": "box"}, 4.0, None, rng)["x"] for _ in range(4000)]
    assert abs(np.std(values) - 4.0) < 0.2 and abs(np.mean(values)) < 0.3
