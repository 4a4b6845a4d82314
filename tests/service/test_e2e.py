"""System tests: real uvicorn (`pzdrig serve`) against the standalone `pzdrig sim-rig` over socketcand
and the amplifier pty; crash (kill -9) and restart; stateful schemathesis; the web page in headless Chromium."""

from __future__ import annotations

import io
import json
import math
import os
import re
import subprocess
import time
from pathlib import Path

import httpx
import numpy as np
import pandas as pd
import pytest
from pzdrig.service.storage.segments import read_samples

from tests.service.conftest import TERMINAL
from tests.service.fuzz import EXCLUDED, Tally, make_fixtures, run_schemathesis, settle
from tests.service.live import ServeProcess, SimRigProcess, add_user

RATE_HZ = 1000.0
FREQUENCY_HZ = 2.0
CYCLES = 3
FUZZ_CI_EXAMPLES = 10


def sequence(voltages: list[float], cycles: int = CYCLES, warmup_cycles: int = 1) -> dict:
    return {"name": "e2e", "damper_id": "pzd-sim", "sample_rate_hz": RATE_HZ,
            "steps": [{"voltage_v": v, "warmup_cycles": warmup_cycles, "cycles": cycles,
                       "excitation": {"kind": "sine", "frequency_hz": FREQUENCY_HZ, "amplitude_mm": 15.0}}
                      for v in voltages]}


def wait_state(client: httpx.Client, run_id: str, states: set[str], timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        view = client.get(f"/api/v1/runs/{run_id}").json()
        if view["state"] in states or time.monotonic() > deadline:
            return view
        time.sleep(0.1)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory):
    data_dir = tmp_path_factory.mktemp("e2e")
    sim = SimRigProcess()
    config = data_dir / "pzdrig.toml"
    config.write_text(sim.rig_toml())
    token = add_user(data_dir, "op", "operator")
    server = ServeProcess(data_dir, config)
    client = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"}, timeout=30)
    try:
        yield sim, server, client, data_dir, token
    finally:
        client.close()
        server.stop()
        sim.stop()


def test_three_voltage_sequence_over_http(live) -> None:
    sim, server, client, data_dir, _ = live
    response = client.post("/api/v1/runs", json={"sequence": sequence([0.0, 75.0, 150.0])})
    assert response.status_code == 202, response.text
    run_id = response.json()["id"]
    view = wait_state(client, run_id, TERMINAL, 60)
    assert view["state"] == "completed", view
    docs = client.get(f"/api/v1/runs/{run_id}/documents").json()
    assert docs["stop"]["counter_gaps"] == 0 and docs["faults"] == []
    table = read_samples(data_dir / "runs" / run_id / "samples").to_pandas()
    expected = CYCLES * RATE_HZ / FREQUENCY_HZ
    for step in docs["steps"]:
        rows = table[table["step"] == step["index"]]
        assert len(rows) == step["samples"] == expected
        recorded_duration_s = rows["time_s"].iloc[-1] - rows["time_s"].iloc[0] + 1 / RATE_HZ
        assert len(rows) == pytest.approx(RATE_HZ * recorded_duration_s, abs=1e-6)  # samples == rate x duration
        assert set(np.diff(rows["sample_counter"].to_numpy().astype(int)) % 65536) == {1}  # no counter gap
        assert abs(rows["voltage_v"].mean() - step["voltage_v"]) < 2.0
    summary = client.get(f"/api/v1/runs/{run_id}/summary").json()
    energies = [s["energy_j"] for s in summary]
    assert energies[0] < energies[1] < energies[2], energies  # dissipated energy rises with voltage
    csv = pd.read_csv(io.StringIO(client.get(f"/api/v1/runs/{run_id}/data.csv").text))
    assert len(csv) == 3 * expected


def fuzz(live, tmp_path: Path, max_examples: int, seed: int | None, timeout_s: float, live_run_s: float) -> Tally:
    """Stateful schemathesis as a fresh admin, from the fixtures' resources; the rig left idle after."""
    _, server, _, data_dir, _ = live
    name = f"fuzz-{tmp_path.name}"
    headers = {"Authorization": f"Bearer {add_user(data_dir, name, 'admin')}"}
    with httpx.Client(base_url=server.url, headers=headers, timeout=30) as admin:
        known = make_fixtures(admin, data_dir, protected_users=[name, "op"], live_run_s=live_run_s)
        started = time.monotonic()
        try:
            result, tally = run_schemathesis(server.url, headers["Authorization"].split()[1], known, tmp_path,
                                             max_examples, seed, timeout_s)
        finally:
            settle(admin)
    summary = {**tally.summary(), "max_examples_per_operation": max_examples, "seed": seed,
               "wall_s": round(time.monotonic() - started, 1)}
    print(json.dumps(summary))
    assert result.returncode == 0, result.stdout[-6000:] + result.stderr[-2000:]
    assert summary["server_errors"] == 0, summary
    assert tally.phases["stateful"] > 0, summary  # the links were followed
    assert tally.share(404) < 0.2, summary  # the core was reached, not the 404 path
    assert summary["not_called"] == [], summary
    assert summary["without_2xx"] == [], summary  # every operation succeeded at least once (fuzz.NO_2XX_EXPECTED)
    return tally


def test_schemathesis_stateful_no_server_error(live, tmp_path: Path) -> None:
    """CI: a fixed seed and a modest number of examples per operation, all four phases."""
    fuzz(live, tmp_path, max_examples=FUZZ_CI_EXAMPLES, seed=1, timeout_s=600, live_run_s=60)


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("PZDRIG_FUZZ_EXAMPLES"),
                    reason="opt-in: PZDRIG_FUZZ_EXAMPLES=2000 (total examples) runs the long stateful fuzz")
def test_schemathesis_stateful_many_examples(live, tmp_path: Path) -> None:
    """Opt-in: at least PZDRIG_FUZZ_EXAMPLES responses in all, a random seed unless PZDRIG_FUZZ_SEED."""
    total = int(os.environ["PZDRIG_FUZZ_EXAMPLES"])
    operations = len([m for p, ms in httpx.get(f"{live[1].url}/openapi.json").json()["paths"].items()
                      for m in ms if not re.search(EXCLUDED, p)])
    seed = int(os.environ["PZDRIG_FUZZ_SEED"]) if os.environ.get("PZDRIG_FUZZ_SEED") else None
    tally = fuzz(live, tmp_path, max_examples=math.ceil(total / operations), seed=seed, timeout_s=7200,
                 live_run_s=300)
    assert len(tally.records) >= total, tally.summary()


def test_web_page_in_headless_chromium(live) -> None:
    playwright_api = pytest.importorskip("playwright.sync_api")
    if not Path("/usr/bin/chromium").exists():
        pytest.skip("no /usr/bin/chromium")
    _, server, client, _, token = live
    for run in client.get("/api/v1/runs").json():
        if run["state"] not in TERMINAL:
            client.post(f"/api/v1/runs/{run['id']}/abort")
            wait_state(client, run["id"], TERMINAL, 20)
    client.post("/api/v1/rig/reset")
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"])
        try:
            page = browser.new_page()
            page.goto(server.url + "/")
            page.fill("#token", token)
            page.click("#token-save")
            page.wait_for_function("document.getElementById('whoami').textContent === 'token accepted'")
            page.wait_for_function("document.getElementById('rig-status').textContent.includes('rig state')")
            page.fill("#template-params", '{"voltage_steps": 2, "cycles": 2, "warmup_cycles": 1, '
                                          '"frequency_hz": 2, "amplitude_mm": 10, "sample_rate_hz": 500}')
            page.click("#start")
            page.wait_for_function("document.getElementById('run-id').textContent.length > 5", timeout=10000)
            page.wait_for_function("document.getElementById('run-progress').value > 0.2", timeout=30000)
            page.wait_for_function("document.getElementById('live-sample').textContent.includes('mm')",
                                   timeout=10000)
            page.wait_for_function("document.getElementById('run-state').textContent === 'completed'",
                                   timeout=30000)
            run_id = page.text_content("#run-id")
        finally:
            browser.close()
    assert client.get(f"/api/v1/runs/{run_id}").json()["state"] == "completed"


def _crash_mid_run(tmp_path: Path) -> tuple[SimRigProcess, Path, dict, str]:
    """Start sim + service, start a long run, kill -9 the service mid-run; check the rig's watchdog."""
    sim = SimRigProcess()
    config = tmp_path / "pzdrig.toml"
    config.write_text(sim.rig_toml())
    token = add_user(tmp_path, "op", "operator")
    headers = {"Authorization": f"Bearer {token}"}
    server = ServeProcess(tmp_path, config)
    try:
        run_id = httpx.post(f"{server.url}/api/v1/runs", headers=headers,
                            json={"sequence": sequence([100.0], cycles=40)}).json()["id"]
        deadline = time.monotonic() + 30
        while httpx.get(f"{server.url}/api/v1/runs/{run_id}", headers=headers).json()["samples"] < 1500:
            assert time.monotonic() < deadline, "run never recorded 1.5 s of samples"
            time.sleep(0.1)
        assert sim.control({"cmd": "truth"})["truth"]["rig_state"] == 2  # RUNNING
    except BaseException:
        server.stop()
        sim.stop()
        raise
    server.kill9()
    killed_at = time.monotonic()
    while True:  # the rig's heartbeat watchdog (100 ms) must stop the actuator by itself
        truth = sim.control({"cmd": "truth"})["truth"]
        if truth["rig_state"] == 4 and truth["fault_bits"] & (1 << 1) and abs(truth["amplifier_voltage_v"]) < 1.0:
            break  # FAULT, HEARTBEAT_LOST, and the amplifier (line hung up) discharged from 100 V
        if time.monotonic() - killed_at > 2.0:
            sim.stop()
            raise AssertionError(f"rig not safe 2 s after the service died: {truth}")
        time.sleep(0.02)
    return sim, config, headers, run_id


def _check_interrupted(server: ServeProcess, headers: dict, run_id: str) -> None:
    view = httpx.get(f"{server.url}/api/v1/runs/{run_id}", headers=headers).json()
    assert view["state"] == "interrupted"
    docs = httpx.get(f"{server.url}/api/v1/runs/{run_id}/documents", headers=headers).json()
    assert docs["stop"]["exit_status"] == "interrupted"
    csv = pd.read_csv(io.StringIO(httpx.get(f"{server.url}/api/v1/runs/{run_id}/data.csv", headers=headers).text))
    assert len(csv) >= 1000  # flushed data survives, up to the last flush
    assert np.all(np.diff(csv["time_s"]) > 0)


def test_kill9_mid_run_rig_goes_safe_and_run_reads_interrupted(tmp_path: Path) -> None:
    """kill -9 mid-run; the sim rig goes safe by its watchdog (latched FAULT); the service restarted
    against that same latched rig reads the run `interrupted` and exports its data."""
    sim, config, headers, run_id = _crash_mid_run(tmp_path)
    restarted = None
    try:
        restarted = ServeProcess(tmp_path, config, startup_timeout_s=30.0)
        _check_interrupted(restarted, headers, run_id)
    finally:
        if restarted is not None:
            restarted.stop()
        sim.stop()


def test_quick_start_serve_sim_on_fresh_data_dir(tmp_path: Path) -> None:
    """`pzdrig serve --sim` on an empty data dir prints where the data go, how to add a user, and a
    one-time admin token that works."""
    import os
    import signal

    from tests.service.live import PZDRIG, free_port

    data_dir = tmp_path / "fresh"
    port = free_port()
    process = subprocess.Popen([*PZDRIG, "serve", "--sim", "--data-dir", str(data_dir), "--port", str(port)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env={k: v for k, v in os.environ.items() if not k.startswith("PZDRIG_")})
    try:
        lines = []
        while not any("add a user:" in line for line in lines):
            line = process.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)
        text = "".join(lines)
        assert f"data directory: {data_dir.resolve()}" in text
        assert "pzdrig users add NAME --role operator" in text
        token = lines[[i for i, line in enumerate(lines) if "shown only this once" in line][0] + 1].strip()
        deadline = time.monotonic() + 30
        while True:
            try:
                response = httpx.get(f"http://127.0.0.1:{port}/api/v1/users",
                                     headers={"Authorization": f"Bearer {token}"}, timeout=2)
                break
            except httpx.HTTPError:
                assert time.monotonic() < deadline
                time.sleep(0.2)
        assert response.status_code == 200 and response.json()[0]["role"] == "admin"
        assert (data_dir / "pzdrig.sqlite3").is_file()
        run = httpx.post(f"http://127.0.0.1:{port}/api/v1/runs", headers={"Authorization": f"Bearer {token}"},
                         json={"sequence": sequence([50.0], cycles=20)}).json()
        wait_state(httpx.Client(base_url=f"http://127.0.0.1:{port}", headers={"Authorization": f"Bearer {token}"}),
                   run["id"], {"running"}, 20)
    finally:
        process.send_signal(signal.SIGTERM)  # SIGTERM mid-run: the service stops the run and the rig
        rest = process.communicate(timeout=30)[0]
    assert process.returncode == 0, rest
    assert "stopped; rig safe" in rest
    from pzdrig.service.storage.db import Database

    row = Database(data_dir / "pzdrig.sqlite3").get_run(run["id"])
    assert row["state"] == "aborted" and row["reason"] == "service shutdown"
