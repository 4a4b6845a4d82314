"""Preparing any record for the fit: sines through ``identify.preprocess.prepare`` (steady cycles), step
and random records here (``prepare_transient``).

A step or random record has no cycles: its arrays are centred (mean displacement removed) and kept
unfiltered (the excitation is broadband; the force as measured); velocity = d/dt of the displacement
when not measured. ``cycle_starts`` then holds consecutive chunks of ``CHUNK_S`` (the fit windows'
scored parts, ``identify.windows``), ``steady`` every chunk after the first ``RUN_IN_S`` of the record
(the hysteretic state and the input lag need a history); ``frequency_hz`` is the displacement's
power-weighted mean frequency and ``amplitude_m`` sqrt(2) x its RMS (the equivalent sine).
"""

from __future__ import annotations

import numpy as np
from pzdrig.identify.dataset import TestRecord
from pzdrig.identify.errors import DataError
from pzdrig.identify.preprocess import PreparedTest, estimate_frequency, input_varies, prepare
from pzdrig.identify.record_kind import detect_kind

CHUNK_S = 2.0  # scored length of one fit window of a step/random record
RUN_IN_S = 0.5  # history simulated (not scored) before each chunk and at the record's start
MIN_SCORED_S = 0.5  # a step/random record needs at least this much after its run-in


def mean_frequency(time_s: np.ndarray, displacement_m: np.ndarray) -> float:
    """Power-weighted mean frequency (Hz) of the centred displacement."""
    dt = float(np.median(np.diff(time_s)))
    x = displacement_m - displacement_m.mean()
    power = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(len(x), dt)
    power[0] = 0.0
    return float(np.sum(freqs * power) / np.sum(power)) if power.sum() > 0 else 0.0


def prepare_record(record: TestRecord, input_span: float) -> PreparedTest:
    """A sine through ``prepare`` (its kind ``sine``), a step or random record through
    ``prepare_transient``; the kind from ``identify.record_kind.detect_kind``."""
    t = np.asarray(record.time_s, float)
    varies = input_varies(record.input_u, input_span)
    freq = estimate_frequency(t, np.asarray(record.displacement_m, float))
    kind = detect_kind(t, record.displacement_m, record.input_u, freq, varies, record.provenance,
                       declared_sine=record.frequency_hz is not None)
    if kind == "sine":
        return prepare(record, input_span=input_span)
    return prepare_transient(record, kind, varies)


def prepare_transient(record: TestRecord, kind: str, varies: bool) -> PreparedTest:
    """Centre a step or random record and cut it into chunks (see the module docstring)."""
    src = record.source or record.name
    t = np.asarray(record.time_s, float)
    t = t - t[0]
    duration = float(t[-1])
    if duration < RUN_IN_S + MIN_SCORED_S:
        raise DataError(src, "time", f"a {kind} record needs at least {RUN_IN_S + MIN_SCORED_S:g} s "
                                     f"(a {RUN_IN_S:g} s run-in + {MIN_SCORED_S:g} s scored); it lasts {duration:.3g} s")
    offset = float(np.mean(record.displacement_m))
    x = np.asarray(record.displacement_m, float) - offset
    if record.velocity_m_s is None:
        v, measured = np.gradient(x, t), False
    else:
        v, measured = np.asarray(record.velocity_m_s, float), True
    first = int(np.searchsorted(t, RUN_IN_S))
    n_chunks = max(1, int(round((duration - RUN_IN_S) / CHUNK_S)))
    starts = np.unique(np.linspace(first, len(t), n_chunks + 1).round().astype(int))
    starts = np.concatenate([[0], starts]) if starts[0] > 0 else starts
    temps = None
    if record.damper_temperature_c is not None:
        temps = (float(record.damper_temperature_c.min()), float(record.damper_temperature_c.max()))
    return PreparedTest(
        name=record.name, time_s=t, displacement_m=x, velocity_m_s=v,
        force_n=np.asarray(record.force_n, float), input_u=np.asarray(record.input_u, float),
        level=record.level, frequency_hz=mean_frequency(t, x), amplitude_m=float(np.sqrt(2) * np.std(x)),
        cycle_starts=starts, steady=list(range(1, len(starts) - 1)), velocity_measured=measured,
        nominal_frequency_hz=record.frequency_hz, nominal_amplitude_m=record.amplitude_m,
        displacement_offset_m=offset, temperature_c=temps, source=src, provenance=dict(record.provenance),
        input_varies=varies, kind=kind)
