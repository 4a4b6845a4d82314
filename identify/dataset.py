"""Test records and the readers that produce them: dataset manifests (TOML) and pzdrig run directories.

A ``TestRecord`` is one sinusoidal test at one control level, in SI: time_s, displacement_m,
velocity_m_s (None when not measured), force_n, input_u (the control input per sample, V or A),
damper_temperature_c (per sample or None). Readers check the raw data (see ``quality``) and raise
``DataError`` naming the file, the column and the problem.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from identify.errors import DataError
from identify.quality import check_raw_record
from identify.units import UnitError, to_si_factor

REQUIRED_COLUMNS = ("time", "displacement", "force")
OPTIONAL_COLUMNS = ("velocity", "input", "temperature")
FORMAT_KINDS = ("text", "csv", "parquet")


@dataclass
class TestRecord:
    """One test (one control level, one amplitude and frequency), all arrays SI, same length."""

    __test__ = False  # not a pytest class

    name: str
    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray | None
    force_n: np.ndarray
    input_u: np.ndarray
    input_name: str = "input"
    input_unit: str = ""
    amplitude_m: float | None = None
    frequency_hz: float | None = None
    damper_temperature_c: np.ndarray | None = None
    source: str = ""
    provenance: dict = field(default_factory=dict)
    nominal_input: float | None = None

    @property
    def level(self) -> float:
        """The nominal control input of the test (the set point if known, else the median of input_u)."""
        return float(self.nominal_input) if self.nominal_input is not None else float(np.median(self.input_u))


@dataclass
class Dataset:
    """Tests from one or more sources plus their provenance (file sha256 or run ids)."""

    tests: list[TestRecord]
    input_name: str
    input_unit: str
    provenance: list[dict]


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _read_table(path: Path, kind: str, columns: list[str]) -> pd.DataFrame:
    if not path.is_file():
        raise DataError(str(path), None, "file not found")
    if kind == "parquet":
        frame = pd.read_parquet(path)
    elif kind == "csv":
        frame = pd.read_csv(path, comment="#")
        if not set(columns) & set(frame.columns):  # no header line
            frame = pd.read_csv(path, comment="#", header=None)
    else:
        frame = pd.read_csv(path, sep=r"\s+", header=None, comment="#", engine="python")
    if list(frame.columns) == list(range(frame.shape[1])):  # positional columns
        if frame.shape[1] < len(columns):
            missing = columns[frame.shape[1]]
            raise DataError(str(path), missing, f"missing column: the file has {frame.shape[1]} columns, "
                                                f"the manifest names {len(columns)}")
        frame = frame.iloc[:, : len(columns)]
        frame.columns = columns
    for name in columns:
        if name not in frame.columns:
            raise DataError(str(path), name, f"missing column (file has {list(frame.columns)})")
    for name in columns:
        if not pd.api.types.is_numeric_dtype(frame[name]):
            converted = pd.to_numeric(frame[name], errors="coerce")
            bad = int(converted.isna().sum() - frame[name].isna().sum())
            if bad:
                raise DataError(str(path), name, f"{bad} non-numeric values")
            frame[name] = converted
    return frame


def load_manifest(manifest_path: str | Path) -> Dataset:
    """Read a dataset manifest (TOML) and every test it lists; paths are relative to the manifest.

    Required: ``[input]`` name/unit, ``[format]`` kind/columns/units, ``[[tests]]`` file/input
    (optional amplitude_mm, frequency_hz). Columns may be named with their role (time, displacement,
    velocity, force, input, temperature); a ``[format.roles]`` table maps other names to roles.
    """
    path = Path(manifest_path)
    src = str(path)
    if not path.is_file():
        raise DataError(src, None, "manifest not found")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise DataError(src, None, f"not valid TOML: {exc}") from None
    input_spec = doc.get("input")
    if not isinstance(input_spec, dict) or "unit" not in input_spec:
        raise DataError(src, None, "manifest needs an [input] table with 'name' and 'unit'")
    input_name = str(input_spec.get("name", "input"))
    input_unit = str(input_spec["unit"])
    try:
        input_factor = to_si_factor(input_unit)
    except UnitError as exc:
        raise DataError(src, "input", str(exc)) from None
    fmt = doc.get("format")
    if not isinstance(fmt, dict):
        raise DataError(src, None, "manifest needs a [format] table with 'kind', 'columns' and 'units'")
    kind = str(fmt.get("kind", "text"))
    if kind not in FORMAT_KINDS:
        raise DataError(src, None, f"[format] kind '{kind}' is not one of {FORMAT_KINDS}")
    columns = [str(c) for c in fmt.get("columns", [])]
    units = {str(k): str(v) for k, v in dict(fmt.get("units", {})).items()}
    roles = {c: c for c in columns}
    roles.update({str(k): str(v) for k, v in dict(fmt.get("roles", {})).items()})
    role_to_column = {role: col for col, role in roles.items() if col in columns}
    for role in REQUIRED_COLUMNS:
        if role not in role_to_column:
            raise DataError(src, role, f"missing column: [format] columns {columns} name no '{role}'")
    factors: dict[str, float] = {}
    for role, col in role_to_column.items():
        if role not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS:
            continue
        if role == "input":
            unit = units.get(col, input_unit)
        elif col not in units:
            raise DataError(src, col, "no unit given in [format] units")
        else:
            unit = units[col]
        try:
            factors[role] = to_si_factor(unit)
        except UnitError as exc:
            raise DataError(src, col, str(exc)) from None
    tests_spec = doc.get("tests", [])
    if not tests_spec:
        raise DataError(src, None, "empty manifest: no [[tests]] entries")
    tests: list[TestRecord] = []
    provenance: list[dict] = []
    for index, spec in enumerate(tests_spec):
        if "file" not in spec or "input" not in spec:
            raise DataError(src, None, f"[[tests]] entry {index} needs 'file' and 'input'")
        file_path = (path.parent / str(spec["file"])).resolve()
        frame = _read_table(file_path, kind, columns)
        arrays = {role: frame[col].to_numpy(dtype=float) * factors[role]
                  for role, col in role_to_column.items() if role in factors}
        level = float(spec["input"]) * input_factor
        n = len(arrays["time"])
        input_u = arrays.get("input", np.full(n, level))
        digest = sha256_of(file_path)
        record = TestRecord(
            name=Path(spec["file"]).stem,
            time_s=arrays["time"],
            displacement_m=arrays["displacement"],
            velocity_m_s=arrays.get("velocity"),
            force_n=arrays["force"],
            input_u=input_u,
            input_name=input_name,
            input_unit=input_unit,
            amplitude_m=float(spec["amplitude_mm"]) * 1e-3 if "amplitude_mm" in spec else None,
            frequency_hz=float(spec["frequency_hz"]) if "frequency_hz" in spec else None,
            damper_temperature_c=arrays.get("temperature"),
            source=str(file_path),
            provenance={"file": str(spec["file"]), "sha256": digest},
            nominal_input=level,
        )
        check_raw_record(record)
        tests.append(record)
        provenance.append({"manifest": str(path), "file": str(spec["file"]), "sha256": digest})
    return Dataset(tests=tests, input_name=input_name, input_unit=input_unit, provenance=provenance)


RUN_COLUMNS = ("time_s", "displacement_m", "velocity_m_s", "force_n", "voltage_v", "damper_temperature_c", "step")


def commanded_input(time_s: np.ndarray, commands: list, source: str, step_index: int) -> np.ndarray:
    """The setpoint in force at each sample: the last of ``commands`` ([{"time_s", "voltage_v"}], rig
    clock, in order) at or before the sample's time (the first command before its time)."""
    where = f"steps[{step_index}].voltage_commands"
    try:
        times = np.array([float(c["time_s"]) for c in commands])
        volts = np.array([float(c["voltage_v"]) for c in commands])
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(source, where, f"each entry needs numeric 'time_s' and 'voltage_v' ({exc})") from None
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(volts))):
        raise DataError(source, where, "non-finite time_s or voltage_v")
    if np.any(np.diff(times) < 0):
        i = int(np.argmax(np.diff(times) < 0)) + 1
        raise DataError(source, where, f"time_s decreases at entry {i} ({times[i - 1]:g} -> {times[i]:g} s)")
    index = np.searchsorted(times, np.asarray(time_s, float), side="right") - 1
    return volts[np.clip(index, 0, len(volts) - 1)]


def load_run(run_dir: str | Path) -> Dataset:
    """Read a pzdrig run directory (run.json + samples/segment-*.parquet), one TestRecord per step."""
    run_path = Path(run_dir)
    src = str(run_path / "run.json")
    if not (run_path / "run.json").is_file():
        raise DataError(src, None, "run.json not found (not a pzdrig run directory)")
    doc = json.loads((run_path / "run.json").read_text())
    start = doc.get("start", {})
    run_id = str(start.get("run_id") or start.get("uid") or run_path.name)
    steps = {int(s["index"]): s for s in doc.get("steps", [])}
    segments = sorted((run_path / "samples").glob("segment-*.parquet"))
    if not segments:
        raise DataError(str(run_path / "samples"), None, "no samples/segment-*.parquet files")
    frames = []
    for seg in segments:
        frame = pd.read_parquet(seg)
        for col in ("time_s", "displacement_m", "force_n", "step"):
            if col not in frame.columns:
                raise DataError(str(seg), col, f"missing column (file has {list(frame.columns)})")
        frames.append(frame)
    samples = pd.concat(frames, ignore_index=True)
    tests: list[TestRecord] = []
    for step_index, group in samples.groupby("step", sort=True):
        step_index = int(step_index)
        meta = steps.get(step_index, {})
        n = len(group)
        voltage = (group["voltage_v"].to_numpy(float) if "voltage_v" in group
                   else np.full(n, float(meta.get("voltage_v", np.nan))))
        record = TestRecord(
            name=f"{run_id}/step{step_index:03d}",
            time_s=group["time_s"].to_numpy(float),
            displacement_m=group["displacement_m"].to_numpy(float),
            velocity_m_s=group["velocity_m_s"].to_numpy(float) if "velocity_m_s" in group else None,
            force_n=group["force_n"].to_numpy(float),
            input_u=voltage,
            input_name="voltage",
            input_unit="V",
            amplitude_m=float(meta["amplitude_mm"]) * 1e-3 if "amplitude_mm" in meta else None,
            frequency_hz=float(meta["frequency_hz"]) if "frequency_hz" in meta else None,
            damper_temperature_c=(group["damper_temperature_c"].to_numpy(float)
                                  if "damper_temperature_c" in group else None),
            source=f"{run_path}/samples (step {step_index})",
            provenance={"run_id": run_id, "step": step_index},
            nominal_input=float(meta["voltage_v"]) if "voltage_v" in meta else None,
        )
        if "voltage_v" in meta and "voltage_v" not in group:
            record.input_u = np.full(n, float(meta["voltage_v"]))
        if meta.get("voltage_commands"):
            # a step that switched the voltage during the motion: the input is the commanded setpoint
            # (the measured voltage_v column is the amplifier poll, too coarse in time for the input lag)
            record.input_u = commanded_input(record.time_s, meta["voltage_commands"], src, step_index)
            record.provenance["input_source"] = "voltage_commands"
        check_raw_record(record)
        tests.append(record)
    if not tests:
        raise DataError(src, None, "run holds no samples")
    return Dataset(tests=tests, input_name="voltage", input_unit="V",
                   provenance=[{"run_id": run_id, "path": str(run_path)}])


def load_sources(sources: list[str | Path], data_dir: Path | None = None) -> Dataset:
    """Load manifests (``*.toml``), run directories, or run ids (looked up in ``data_dir/runs``)."""
    if not sources:
        raise DataError("<sources>", None, "no manifest or run given")
    parts: list[Dataset] = []
    for source in sources:
        path = Path(source)
        if path.is_file() and path.suffix == ".toml":
            parts.append(load_manifest(path))
        elif path.is_dir() and (path / "run.json").is_file():
            parts.append(load_run(path))
        elif path.is_dir() and (path / "manifest.toml").is_file():
            parts.append(load_manifest(path / "manifest.toml"))
        elif data_dir is not None and (Path(data_dir) / "runs" / str(source) / "run.json").is_file():
            parts.append(load_run(Path(data_dir) / "runs" / str(source)))
        else:
            where = f" (nor a run id in {Path(data_dir) / 'runs'})" if data_dir else ""
            raise DataError(str(source), None, f"not a manifest (.toml), run directory or run id{where}")
    units = {(p.input_name, p.input_unit) for p in parts}
    if len({u for _, u in units}) > 1:
        raise DataError(", ".join(map(str, sources)), "input", f"sources mix control-input units {sorted(units)}")
    return Dataset(tests=[t for p in parts for t in p.tests], input_name=parts[0].input_name,
                   input_unit=parts[0].input_unit, provenance=[d for p in parts for d in p.provenance])
