"""The supervisor's named records (agents/supervision/layout.py): one field table each for
the parameters and the per-train state, every field with a unit and a meaning, the settings
by their names, and the float rows the supervisor keeps viewed as those records."""

from __future__ import annotations

import numpy as np

from agents import supervisor as SV
from agents.supervision import layout as L


def test_every_field_has_a_unit_and_a_meaning_and_a_unique_name():
    for fields in (L.PARAMS_FIELDS, L.STATE_FIELDS):
        names = [f.name for f in fields]
        assert len(names) == len(set(names))
        assert all(f.unit and len(f.meaning) > 8 for f in fields)


def test_the_parameters_hold_every_setting_by_its_name_first():
    assert tuple(f.name for f in L.PARAMS_FIELDS[:len(L.SETTINGS)]) == tuple(L.SETTINGS)
    assert SV.SETTINGS is L.SETTINGS
    core = SV.SupervisorCore({"timer_s": 3.5})
    rec = L.records(core.default[None], L.PARAMS_DTYPE)[0]
    for k, v in core.settings.items():
        assert rec[k] == v
    assert rec["timer_s"] == 3.5 and rec["dt"] == 0.1
    assert core.default.shape == (L.NP,) == (L.PARAMS_DTYPE.itemsize // 8,)


def test_the_named_slots_are_the_fields_and_a_record_view_writes_the_rows():
    assert SV.P_RPERIOD == L.slot(L.PARAMS_DTYPE, "radar_period")
    assert SV.P_FREEZE_ON == L.slot(L.PARAMS_DTYPE, "freeze_on")
    S = np.zeros((3, L.NS))
    st = L.records(S, L.STATE_DTYPE)
    st["vref"][1] = 4.5
    st["iso"][2, L.RADAR] = 1.0
    assert S[1, L.slot(L.STATE_DTYPE, "vref")] == 4.5
    assert S[2, L.slot(L.STATE_DTYPE, "iso") + L.RADAR] == 1.0
    assert S.sum() == 5.5


def test_the_core_exposes_its_rows_as_records():
    core = SV.SupervisorCore()
    core.ensure(2)
    core.state["tfb"][1] = 1000.0
    assert core.S[1, L.slot(L.STATE_DTYPE, "tfb")] == 1000.0
    assert np.array_equal(core.params["dt"], [0.1, 0.1])
