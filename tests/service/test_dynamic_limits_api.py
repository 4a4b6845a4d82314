"""Every pre-run check of the dynamic step kinds over the API: 422 naming the field and the limit, no
run queued (the rig never moves); the templates are listed with a description and build valid sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pzdrig.service.sequence_limits import (
    DEFAULT_ACCELERATION_LIMIT_M_S2,
    DEFAULT_SERVO_BANDWIDTH_HZ,
    DWELL_MIN_S,
)

RANDOM = {"kind": "random", "rms_mm": 2.0, "band_low_hz": 0.5, "band_high_hz": 8.0, "duration_s": 2.0}
TRIANGLE = {"kind": "triangle", "amplitude_mm": 10.0, "velocity_mm_s": 50.0}


def sequence(excitation: dict, input_pattern: dict | None = None, **extra: object) -> dict:
    step: dict = {"voltage_v": 0.0, "excitation": excitation}
    if input_pattern is not None:
        step["input"] = input_pattern
    return {"name": "limits", "sample_rate_hz": 500.0, "steps": [step], **extra}


def playback_above_servo() -> dict:
    t = np.arange(0.0, 2.0, 1e-3)
    x = 1e-3 * np.sin(2 * math.pi * 1.0 * t) + 0.5e-3 * np.sin(2 * math.pi * 40.0 * t)
    return {"kind": "playback", "time_s": t.tolist(), "displacement_m": x.tolist()}


def stroke_mm(api) -> float:
    return api.service.rig.limits.stroke_limit_m * 1e3


def velocity_mm_s(api) -> float:
    return api.service.rig.limits.velocity_limit_m_s * 1e3


@pytest.mark.parametrize(("body", "field", "limit"), [
    (sequence({**TRIANGLE, "amplitude_mm": 60.0}), "steps[0].excitation.amplitude_mm", stroke_mm),
    (sequence({**TRIANGLE, "amplitude_mm": 40.0, "velocity_mm_s": 1200.0, "acceleration_mm_s2": 45_000.0}),
     "steps[0].excitation.velocity_mm_s", velocity_mm_s),
    (sequence({**TRIANGLE, "velocity_mm_s": 600.0}), "steps[0].excitation.velocity_mm_s",
     math.sqrt(0.010 * 20.0) * 1e3),  # 10 mm at 20 m/s^2 peaks at 447 mm/s: no constant velocity
    (sequence({**TRIANGLE, "velocity_mm_s": 200.0, "acceleration_mm_s2": 80_000.0}),
     "steps[0].excitation.acceleration_mm_s2", DEFAULT_ACCELERATION_LIMIT_M_S2),
    (sequence({**RANDOM, "rms_mm": 30.0, "band_high_hz": 2.0}), "steps[0].excitation.rms_mm", stroke_mm),
    (sequence({**RANDOM, "band_high_hz": 30.0}), "steps[0].excitation.band_high_hz", DEFAULT_SERVO_BANDWIDTH_HZ),
    (sequence({"kind": "multisine", "amplitude_mm": 2.0, "f_min_hz": 1.0, "f_max_hz": 40.0, "count": 5,
               "duration_s": 2.0}), "steps[0].excitation.f_max_hz", DEFAULT_SERVO_BANDWIDTH_HZ),
    (sequence({"kind": "multisine", "amplitude_mm": 2.0, "frequencies_hz": [1.0, 30.0], "duration_s": 2.0}),
     "steps[0].excitation.frequencies_hz", DEFAULT_SERVO_BANDWIDTH_HZ),
    (sequence(playback_above_servo()), "steps[0].excitation.displacement_m", DEFAULT_SERVO_BANDWIDTH_HZ),
    (sequence(RANDOM, {"kind": "telegraph", "levels_v": [0.0, 160.0], "dwell_s": 0.05}),
     "steps[0].input.levels_v", 150.0),
    (sequence(RANDOM, {"kind": "steps", "times_s": [0.5], "voltages_v": [-30.0]}), "steps[0].input.voltages_v", -20.0),
    (sequence(RANDOM, {"kind": "telegraph", "levels_v": [0.0, 150.0], "dwell_s": 0.005}),
     "steps[0].input.dwell_s", DWELL_MIN_S),
    (sequence(RANDOM, {"kind": "steps", "times_s": [0.5, 0.505], "voltages_v": [100.0, 0.0]}),
     "steps[0].input.times_s", DWELL_MIN_S),
    (sequence(RANDOM, {"kind": "steps", "times_s": [2.5], "voltages_v": [100.0]}), "steps[0].input.times_s", 2.0),
    (sequence(RANDOM, {"kind": "random", "mean_v": 60.0, "rms_v": 20.0, "band_high_hz": 5.0, "period_s": 0.005}),
     "steps[0].input.period_s", DWELL_MIN_S),
    (sequence(RANDOM, {"kind": "random", "mean_v": 60.0, "rms_v": 20.0, "band_high_hz": 40.0, "period_s": 0.02}),
     "steps[0].input.band_high_hz", 25.0),
    (sequence(RANDOM, sample_rate_hz=3000.0, monitor=True), "sample_rate_hz", 2500.0),
])
def test_a_dynamic_step_beyond_a_limit_is_422_naming_field_and_limit(api, body: dict, field: str, limit) -> None:
    before = api.service.rig.setpoint_progress()
    response = api.post("/runs", json={"sequence": body})
    assert response.status_code == 422, response.text
    expected = limit(api) if callable(limit) else limit
    items = [item for item in response.json()["detail"]
             if item["field"] == f"sequence.{field}" and item["limit"] == pytest.approx(expected)]
    assert items and f"sequence.{field}" in items[0]["message"], response.json()
    assert not [r for r in api.get("/runs").json() if r["state"] in ("queued", "arming", "running")]
    assert api.service.rig.setpoint_progress() == before  # nothing was streamed


@pytest.mark.parametrize(("excitation", "input_pattern", "field"), [
    ({"kind": "playback", "file": "/etc/hostname"}, None, "sequence.steps[0].excitation"),  # no path over the API
    ({**RANDOM, "band_low_hz": 9.0}, None, "sequence.steps[0].excitation"),                 # band upside down
    ({"kind": "multisine", "amplitude_mm": 1.0, "duration_s": 1.0}, None, "sequence.steps[0].excitation"),
    (RANDOM, {"kind": "telegraph", "levels_v": [0.0, 50.0, 100.0], "dwell_s": 0.05}, "sequence.steps[0].input"),
    ({"kind": "spiral"}, None, "sequence.steps[0].excitation"),
])
def test_a_malformed_dynamic_step_is_422_naming_it(api, excitation: dict, input_pattern: dict | None,
                                                   field: str) -> None:
    response = api.post("/runs", json={"sequence": sequence(excitation, input_pattern)})
    assert response.status_code == 422, response.text
    assert any(item["field"] == field for item in response.json()["detail"]), response.json()


def test_without_monitor_the_full_link_rate_is_allowed_and_an_old_sequence_still_validates(api) -> None:
    stored = api.post("/sequences", json={"sequence": sequence(RANDOM, sample_rate_hz=3000.0)})
    assert stored.status_code == 201, stored.text  # monitor null: off at 3000 Hz, the link carries it
    plain = {"name": "old", "steps": [{"voltage_v": 0, "excitation": {"frequency_hz": 1, "amplitude_mm": 5}}]}
    assert api.post("/sequences", json={"sequence": plain}).status_code == 201


def test_the_dynamic_templates_are_listed_and_build_valid_sequences(api) -> None:
    listed = api.get("/sequences/templates").json()
    for name in ("dynamic-identification", "step-response"):
        assert "constant velocit" in " ".join(listed[name]["description"].split()), listed[name]["description"]
        built = api.post(f"/sequences/templates/{name}", role="viewer", json={})
        assert built.status_code == 200, built.text
        assert built.json()["monitor"] is True and built.json()["sample_rate_hz"] == 2000.0
    ident = api.post("/sequences/templates/dynamic-identification", role="viewer", json={}).json()
    kinds = [(s["excitation"]["kind"], (s.get("input") or {}).get("kind")) for s in ident["steps"]]
    assert kinds == [("sine", None)] * 3 + [("triangle", "steps")] * 3 + [("random", "telegraph"),
                                                                           ("random", "random"),
                                                                           ("random", "telegraph")]
    seeds = [s["excitation"]["seed"] for s in ident["steps"][-3:]]
    assert len(set(seeds)) == 3  # the hold-out record is another realisation
    bad = api.post("/sequences/templates/dynamic-identification", role="viewer", json={"holdout_seed": 1})
    assert bad.status_code == 422
