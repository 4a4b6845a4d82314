"""Record ``sample_logs/``: the characterisation sweep on the in-process simulated rig.

    python -m pzdrig.service.tools.record_sample_logs [--out sample_logs] [--voltages 8] [--cycles 4]
    python -m pzdrig.service.tools.record_sample_logs --voltage-switch-v 150 --half-period-s 0.5   # input lag

Runs the "characterisation" template (1 Hz, 22 mm, -20..150 V, 1 kHz) through the real run engine,
then copies the run directory (run.json, samples/, can.blf) to ``<out>/<name>/`` and adds
``data.csv`` (the CSV export). With ``--voltage-switch-v V --half-period-s S`` every step alternates
between its own voltage and V every S seconds while the actuator runs (default name
``input-lag-sim``); run.json's step documents then list the ``voltage_commands``. The sequence is
checked against the rig's limits first (the same check as the API's).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from pzdrig.service.exports import iter_csv
from pzdrig.service.runtime import Service, new_run_id
from pzdrig.service.sequence_templates import CharacterisationTemplate, InputLagTemplate
from pzdrig.service.sequences import Sequence
from pzdrig.service.settings import Settings
from pzdrig.service.storage.run_store import run_dir

TERMINAL = {"completed", "aborted", "failed", "interrupted"}


def characterisation(name: str, voltages: int, cycles: int, warmup_cycles: int, sample_rate_hz: float,
                     voltage_switch_v: float | None = None, half_period_s: float | None = None) -> Sequence:
    """The characterisation template; with a switch voltage the input-lag template, whose every step
    alternates (both or neither)."""
    if (voltage_switch_v is None) != (half_period_s is None):
        raise ValueError("--voltage-switch-v and --half-period-s go together (give both or neither)")
    common = {"name": name, "damper_id": "pzd-sim", "voltage_steps": voltages, "cycles": cycles,
              "warmup_cycles": warmup_cycles, "sample_rate_hz": sample_rate_hz}
    if voltage_switch_v is None:
        return CharacterisationTemplate(**common).build()
    return InputLagTemplate(**common, switch_voltage_v=voltage_switch_v, half_period_s=half_period_s).build()


def record(out: Path, name: str, voltages: int, cycles: int, warmup_cycles: int, sample_rate_hz: float,
           voltage_switch_v: float | None = None, half_period_s: float | None = None) -> Path:
    sequence = characterisation(name, voltages, cycles, warmup_cycles, sample_rate_hz, voltage_switch_v,
                                half_period_s)
    with tempfile.TemporaryDirectory(prefix="pzdrig-sample-logs-") as tmp:
        service = Service.build(Settings(data_dir=Path(tmp), sim=True))
        service.start()
        try:
            errors = service.check_sequence(sequence)
            if errors:
                raise ValueError("; ".join(f"{error} (limit {error.limit:g})" for error in errors))
            run_id = new_run_id()
            service.engine.submit(run_id, sequence, "record_sample_logs")
            deadline = time.monotonic() + sequence.duration_s * 2 + 60
            while service.db.get_run(run_id)["state"] not in TERMINAL:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"run {run_id} did not finish")
                time.sleep(0.5)
            row = service.db.get_run(run_id)
            if row["state"] != "completed":
                raise RuntimeError(f"run {run_id} ended {row['state']}: {row['reason']}")
        finally:
            service.stop()
        target = out / name
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(run_dir(Path(tmp) / "runs", run_id), target)
    with open(target / "data.csv", "wb") as handle:
        for chunk in iter_csv(target):
            handle.write(chunk)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("sample_logs"))
    parser.add_argument("--name", default=None, help="characterisation-sim, or input-lag-sim when switching")
    parser.add_argument("--voltages", type=int, default=8, help="voltage steps from -20 to 150 V")
    parser.add_argument("--cycles", type=int, default=4, help="recorded cycles per voltage")
    parser.add_argument("--warmup-cycles", type=int, default=2)
    parser.add_argument("--sample-rate-hz", type=float, default=1000.0)
    parser.add_argument("--voltage-switch-v", type=float, default=None,
                        help="V: every step alternates between its voltage and this one (-20..150 V)")
    parser.add_argument("--half-period-s", type=float, default=None,
                        help="s at each voltage when switching (0.05..60 s, below the step's duration)")
    args = parser.parse_args(argv)
    name = args.name or ("characterisation-sim" if args.voltage_switch_v is None else "input-lag-sim")
    try:
        sequence_args = (args.voltages, args.cycles, args.warmup_cycles, args.sample_rate_hz)
        characterisation(name, *sequence_args, args.voltage_switch_v, args.half_period_s)  # bad input: no sim
        target = record(args.out, name, *sequence_args, args.voltage_switch_v, args.half_period_s)
    except ValueError as exc:  # pydantic's ValidationError is one too: it names the field and the limit
        parser.error(str(exc))
    size = sum(p.stat().st_size for p in target.rglob("*") if p.is_file())
    print(f"recorded {target} ({size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
