"""Sequence schema, templates, file formats and rig-limit checks (each error names field and limit)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pydantic import ValidationError
from pzdrig.service.api.errors import limit_of
from pzdrig.service.sequence_templates import (
    CharacterisationTemplate,
    FrequencySweepTemplate,
    VelocitySweepTemplate,
)
from pzdrig.service.sequences import (
    RigEnvelope,
    Sequence,
    check_against_rig,
    link_sample_rate_limit_hz,
    load_sequence_file,
)

ENVELOPE = RigEnvelope(stroke_m=0.05, velocity_m_s=0.5, sample_rate_hz=5000.0)


def seq(**overrides) -> dict:
    base = {"name": "t", "sample_rate_hz": 1000,
            "steps": [{"voltage_v": 0, "excitation": {"frequency_hz": 1, "amplitude_mm": 10}, "cycles": 2}]}
    base.update(overrides)
    return base


def test_characterisation_template_spans_voltages() -> None:
    sequence = CharacterisationTemplate(voltage_steps=8).build()
    voltages = [s.voltage_v for s in sequence.steps]
    assert voltages[0] == -20.0 and voltages[-1] == 150.0 and len(voltages) == 8
    assert all(s.excitation.frequency_hz == 1.0 and s.excitation.amplitude_mm == 22.0 for s in sequence.steps)
    assert check_against_rig(sequence, ENVELOPE) == []


def test_velocity_sweep_uses_fixed_stroke() -> None:
    sequence = VelocitySweepTemplate(amplitude_mm=10, peak_velocities_mm_s=[50, 100], voltages_v=[0, 100]).build()
    assert len(sequence.steps) == 4
    for step, target in zip(sequence.steps, [50, 100, 50, 100], strict=True):
        assert step.excitation.amplitude_mm == 10
        assert math.isclose(step.excitation.peak_velocity_mm_s, target, rel_tol=2e-3)


def test_frequency_sweep() -> None:
    sequence = FrequencySweepTemplate(frequencies_hz=[1, 2], voltages_v=[0]).build()
    assert [s.excitation.frequency_hz for s in sequence.steps] == [1, 2]


@pytest.mark.parametrize(("data", "field", "limit"), [
    (seq(steps=[{"voltage_v": 151, "excitation": {"frequency_hz": 1, "amplitude_mm": 1}}]), ("steps", 0, "voltage_v"), 150),
    (seq(steps=[{"voltage_v": -21, "excitation": {"frequency_hz": 1, "amplitude_mm": 1}}]), ("steps", 0, "voltage_v"), -20),
    (seq(sample_rate_hz=6000), ("sample_rate_hz",), 5000),
    (seq(steps=[]), ("steps",), 1),
    (seq(steps=[{"voltage_v": 0, "excitation": {"frequency_hz": 1, "amplitude_mm": 1}}] * 201), ("steps",), 200),
])
def test_schema_limits_name_field_and_limit(data: dict, field: tuple, limit: float) -> None:
    with pytest.raises(ValidationError) as info:
        Sequence.model_validate(data)
    error = info.value.errors()[0]
    assert error["loc"] == field
    assert limit_of(error["ctx"]) == limit


def test_rig_limits_stroke_velocity_rate_duration() -> None:
    sequence = Sequence.model_validate(seq(steps=[
        {"voltage_v": 0, "excitation": {"frequency_hz": 1, "amplitude_mm": 45, "offset_mm": 10}},
        {"voltage_v": 0, "excitation": {"frequency_hz": 10, "amplitude_mm": 10}},
    ]))
    errors = {e.field: e for e in check_against_rig(sequence, RigEnvelope(0.05, 0.5, 2000.0))}
    assert errors["steps[0].excitation.amplitude_mm"].limit == pytest.approx(50.0)
    assert "55 mm exceeds the actuator stroke 50 mm" in errors["steps[0].excitation.amplitude_mm"].message
    assert errors["steps[1].excitation.frequency_hz"].limit == pytest.approx(500.0)
    assert "628.3 mm/s" in errors["steps[1].excitation.frequency_hz"].message
    assert "sample_rate_hz" not in errors
    fast = Sequence.model_validate(seq(sample_rate_hz=3000))
    assert [e.field for e in check_against_rig(fast, RigEnvelope(0.05, 0.5, 2000.0))] == ["sample_rate_hz"]
    long = Sequence.model_validate(seq(steps=[{"voltage_v": 0, "cycles": 4000,
                                               "excitation": {"frequency_hz": 0.1, "amplitude_mm": 1}}]))
    assert [e.field for e in check_against_rig(long, ENVELOPE, max_duration_s=3600)] == ["steps"]


def test_link_rate_limit_from_bitrate() -> None:
    assert link_sample_rate_limit_hz(None) == 5000
    assert link_sample_rate_limit_hz(1_000_000) == 5000
    assert link_sample_rate_limit_hz(500_000) == 2962


def test_yaml_and_toml_files(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(
        "name: y\nsample_rate_hz: 500\nsteps:\n  - voltage_v: 10\n    cycles: 3\n"
        "    excitation: {kind: sine, frequency_hz: 2, amplitude_mm: 5}\n")
    (tmp_path / "s.toml").write_text(
        'name = "t"\n[temperature_window]\nmin_c = 20\nmax_c = 40\n'
        '[[steps]]\nvoltage_v = 50\n[steps.excitation]\nfrequency_hz = 1\namplitude_mm = 22\n')
    assert load_sequence_file(tmp_path / "s.yaml").steps[0].excitation.frequency_hz == 2
    toml = load_sequence_file(tmp_path / "s.toml")
    assert toml.steps[0].voltage_v == 50 and toml.temperature_window.max_c == 40
    (tmp_path / "s.txt").write_text("")
    with pytest.raises(ValueError, match="unknown sequence file type '.txt'"):
        load_sequence_file(tmp_path / "s.txt")


def test_the_monitor_halves_the_link_rate_when_on_and_is_on_by_default_only_where_it_fits() -> None:
    at_3000 = Sequence.model_validate(seq(sample_rate_hz=3000))
    assert not at_3000.monitor_on(5000.0) and check_against_rig(at_3000, ENVELOPE) == []
    assert Sequence.model_validate(seq(sample_rate_hz=2500)).monitor_on(5000.0)
    forced = Sequence.model_validate(seq(sample_rate_hz=3000, monitor=True))
    errors = check_against_rig(forced, ENVELOPE)
    assert [(e.field, e.limit) for e in errors] == [("sample_rate_hz", 2500.0)] and "monitor" in errors[0].message


def test_field_paths_leave_out_the_kind_tag_pydantic_adds() -> None:
    from pzdrig.service.api.errors import field_path

    assert field_path(("body", "sequence", "steps", 0, "excitation", "triangle", "amplitude_mm")) == \
        "sequence.steps[0].excitation.amplitude_mm"
    assert field_path(("sequence", "steps", 2, "input", "telegraph", "dwell_s")) == "sequence.steps[2].input.dwell_s"
    assert field_path(("sequence", "name", "random")) == "sequence.name.random"  # a tag only after excitation/input


@pytest.mark.parametrize("bad", [
    {"kind": "triangle", "amplitude_mm": 5e-324, "velocity_mm_s": 5e-324},      # found by the fuzzer: a 500
    {"kind": "triangle", "amplitude_mm": 300, "velocity_mm_s": 0.01},           # 30 000 s per move
    {"kind": "random", "rms_mm": 1, "band_low_hz": 0.1, "band_high_hz": 0.2, "duration_s": 1},  # empty band
    {"kind": "multisine", "amplitude_mm": 1, "f_min_hz": 1, "f_max_hz": 20, "count": 500, "duration_s": 1800},
])
def test_a_reference_too_long_or_empty_is_refused_before_any_point_is_made(bad: dict) -> None:
    with pytest.raises(ValidationError):
        Sequence.model_validate(seq(steps=[{"voltage_v": 0, "excitation": bad}]))


def test_a_random_input_whose_band_holds_no_frequency_is_its_mean() -> None:
    step = Sequence.model_validate(seq(steps=[{"voltage_v": 0, "excitation": {"frequency_hz": 2, "amplitude_mm": 1},
                                               "input": {"kind": "random", "mean_v": 40, "rms_v": 10,
                                                         "band_high_hz": 0.001}}])).steps[0]
    assert step.voltage_schedule() == [(0.0, 40.0)]
