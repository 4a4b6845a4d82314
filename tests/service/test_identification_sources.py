"""What ``POST /identifications`` may read: run ids, paths inside the import folder, uploaded files.
Absolute paths, ``..``, NUL bytes and symbolic links out of the folder are 422s naming ``sources[i]``,
no job is created, and no answer or job error names a server path."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.service.conftest import TERMINAL

SECRET = "PZDRIG-SOURCE-SENTINEL"
SAMPLE_RUN = Path(__file__).resolve().parents[2] / "sample_logs" / "characterisation-sim"


def viscous_files(levels=(0.0, 0.5, 1.0), frequency_hz: float = 1.0, amplitude_mm: float = 10.0
                  ) -> tuple[str, dict[str, bytes]]:
    """A manifest and its text files: F = c(u) v with c = 2000 + 8000 u N s/m, 5 cycles at 400 points."""
    t = np.arange(2000) / (400 * frequency_hz)
    w = 2 * np.pi * frequency_hz
    x_mm, v_mm_s = amplitude_mm * np.sin(w * t), amplitude_mm * w * np.cos(w * t)
    lines = ['name = "upload"', "[input]", 'name = "current"', 'unit = "A"', "[format]", 'kind = "text"',
             'columns = ["time", "displacement", "velocity", "force"]',
             'units = { time = "s", displacement = "mm", velocity = "mm/s", force = "N" }']
    files = {}
    rng = np.random.default_rng(3)
    for u in levels:
        force = (2000 + 8000 * u) * v_mm_s * 1e-3
        force = force + 0.01 * np.max(np.abs(force)) * rng.standard_normal(len(t))
        buffer = io.StringIO()
        np.savetxt(buffer, np.column_stack([t, x_mm, v_mm_s, force]))
        name = f"u{u:g}.txt"
        files[name] = buffer.getvalue().encode()
        lines += ["[[tests]]", f'file = "{name}"', f"input = {u!r}", f"amplitude_mm = {amplitude_mm!r}",
                  f"frequency_hz = {frequency_hz!r}"]
    return "\n".join(lines) + "\n", files


@pytest.fixture
def folders(api):
    """The import folder, and a folder next to the data dir holding a readable manifest + secret data."""
    import_dir = api.service.settings.import_path
    import_dir.mkdir(parents=True, exist_ok=True)
    outside = api.service.data_dir.parent / "outside-import"
    outside.mkdir(exist_ok=True)
    manifest, files = viscous_files()
    (outside / "manifest.toml").write_text(manifest)
    for name, content in files.items():
        (outside / name).write_bytes(content)
    (outside / "secret.txt").write_text(SECRET)
    valid = import_dir / "valid-set"
    valid.mkdir(exist_ok=True)
    (valid / "manifest.toml").write_text(manifest)
    for name, content in files.items():
        (valid / name).write_bytes(content)
    return import_dir, outside


def jobs(api) -> int:
    return len(api.get("/identifications").json())


def refused(api, sources: list[str], index: int = 0) -> str:
    """POST the sources; assert a 422 naming sources[index], no job, no server path; the message."""
    before = jobs(api)
    response = api.post("/identifications", role="engineer", json={"sources": sources, "model": "viscous"})
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    assert detail["field"] == f"sources[{index}]", detail
    data_dir = str(api.service.data_dir.resolve())
    message = detail["message"]
    assert data_dir not in message and str(api.service.data_dir.parent) not in message, message
    assert SECRET not in response.text
    assert jobs(api) == before
    return message


def test_absolute_and_escaping_sources_are_refused(api, folders) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    import_dir, outside = folders
    assert "absolute paths are not accepted" in refused(api, ["/etc/passwd"])
    assert "a run id, a path relative to the import folder" in refused(api, ["/etc/passwd"])
    assert "absolute paths" in refused(api, [str(outside / "manifest.toml")])
    assert "'..' leaves" in refused(api, ["../../etc/passwd"])
    assert "'..' leaves" in refused(api, ["sub/../../outside-import/manifest.toml"])
    assert "NUL byte" in refused(api, ["manifest\x00.toml"])
    assert "absolute" in refused(api, ["~root/.ssh/id_rsa"])
    assert "absolute" in refused(api, ["C:\\Windows\\win.ini"])
    assert "neither a run id" in refused(api, ["no-such-run"])
    # the import folder is shown relative to the data dir, never absolute
    assert "import/ in the data directory" in refused(api, ["no-such-run"])
    # the refused one of several is named
    assert "absolute" in refused(api, ["valid-set", "/etc/passwd"], index=1)


def test_symbolic_links_out_of_the_import_folder_are_refused(api, folders) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    import_dir, outside = folders
    (import_dir / "linked-dir").unlink(missing_ok=True)
    (import_dir / "linked-dir").symlink_to(outside, target_is_directory=True)
    (import_dir / "linked.toml").unlink(missing_ok=True)
    (import_dir / "linked.toml").symlink_to(outside / "manifest.toml")
    (import_dir / "passwd").unlink(missing_ok=True)
    (import_dir / "passwd").symlink_to("/etc/passwd")
    assert "resolves outside" in refused(api, ["linked-dir"])
    assert "resolves outside" in refused(api, ["linked-dir/manifest.toml"])
    assert "resolves outside" in refused(api, ["linked.toml"])
    assert "resolves outside" in refused(api, ["passwd"])
    # a manifest inside whose test files lie outside (relative, absolute, or through a link)
    manifest, _ = viscous_files(levels=(0.0,))
    inside = import_dir / "escaping"
    inside.mkdir(exist_ok=True)
    (inside / "up.toml").write_text(manifest.replace('file = "u0.txt"', 'file = "../../../outside-import/u0.txt"'))
    (inside / "abs.toml").write_text(manifest.replace('file = "u0.txt"', 'file = "/etc/passwd"'))
    (inside / "u0.txt").unlink(missing_ok=True)
    (inside / "u0.txt").symlink_to(outside / "u0.txt")
    (inside / "via-link.toml").write_text(manifest)
    assert "[[tests]] entry 0" in refused(api, ["escaping/up.toml"]) and "resolves outside" in refused(
        api, ["escaping/up.toml"])
    assert "absolute paths are not accepted" in refused(api, ["escaping/abs.toml"])
    assert "resolves outside" in refused(api, ["escaping/via-link.toml"])
    # an imported run whose samples link out
    run = import_dir / "linked-run"
    (run / "samples").mkdir(parents=True, exist_ok=True)
    (run / "run.json").write_text("{}")
    (run / "samples" / "segment-00000.parquet").unlink(missing_ok=True)
    (run / "samples" / "segment-00000.parquet").symlink_to(outside / "secret.txt")
    assert "run file 'samples/segment-00000.parquet' resolves outside" in refused(api, ["linked-run"])


def test_a_manifest_in_the_import_folder_is_identified(api, folders) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    import_dir, _ = folders
    manifest, files = viscous_files()
    dataset = import_dir / "viscous-set"
    dataset.mkdir(exist_ok=True)
    (dataset / "manifest.toml").write_text(manifest)
    for name, content in files.items():
        (dataset / name).write_bytes(content)
    for source in ("viscous-set", "viscous-set/manifest.toml"):
        view = finished(api, api.post("/identifications", role="engineer",
                                      json={"sources": [source], "model": "viscous", "damper_id": "pzd-import"}))
        assert view["state"] == "completed", view["error"]
        assert view["controller_export"]["c_min_n_s_per_m"] == pytest.approx(2000, rel=0.05)


def finished(api, response) -> dict:
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    return api.wait(lambda: (v := api.get(f"/identifications/{job_id}").json())["state"] in TERMINAL and v,
                    120, "identification finished")


def upload(api, manifest: str, files: dict[str, bytes], **form):
    parts = [("manifest", ("anything.toml", manifest.encode(), "application/toml"))]
    parts += [("files", (name, content, "text/plain")) for name, content in files.items()]
    return api.client.post("/api/v1/identifications/upload", headers=api.headers(form.pop("role", "engineer")),
                           files=parts, data=form)


def test_uploaded_files_are_identified_and_stored_in_the_job_folder(api) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    manifest, files = viscous_files()
    response = upload(api, manifest, files, model="viscous", damper_id="pzd-upload", seed="0")
    view = finished(api, response)
    assert view["state"] == "completed", view["error"]
    assert view["damper_id"] == "pzd-upload"
    assert view["request"]["sources"] == ["upload:manifest.toml"]
    assert view["request"]["uploaded_bytes"]["u0.5.txt"] == len(files["u0.5.txt"])
    folder = api.service.data_dir / "identifications" / view["id"] / "upload"
    assert sorted(p.name for p in folder.iterdir()) == sorted([*files, "manifest.toml"])
    assert (folder / "u1.txt").read_bytes() == files["u1.txt"]
    assert view["controller_export"]["c_max_n_s_per_m"] == pytest.approx(10000, rel=0.05)
    assert upload(api, manifest, files, role="operator").status_code == 403
    audit = api.get("/audit", role="admin", params={"path_prefix": "/api/v1/identifications/upload"}).json()
    assert audit[0]["request"]["body"] is None and audit[0]["request"]["size_bytes"] > sum(map(len, files.values()))


def test_bad_uploads_are_refused_and_leave_nothing_behind(api) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    manifest, files = viscous_files(levels=(0.0,))
    before = sorted((api.service.data_dir / "identifications").glob("*"))
    for name in ("../evil.txt", "sub/u0.txt", ".hidden", "manifest.toml", "a\x00b"):
        response = upload(api, manifest, {name: files["u0.txt"]})
        assert response.status_code == 422, (name, response.text)
        assert response.json()["detail"][0]["field"] in ("files[0]", "files"), response.text
    twice = api.client.post("/api/v1/identifications/upload", headers=api.headers("engineer"),
                            files=[("manifest", ("m.toml", manifest.encode())), ("files", ("u0.txt", b"1")),
                                   ("files", ("u0.txt", b"2"))])
    assert twice.status_code == 422 and "given twice" in twice.json()["detail"][0]["message"]
    escaping = manifest.replace('file = "u0.txt"', 'file = "../../secret.png"')
    response = upload(api, escaping, files)
    assert response.status_code == 422 and response.json()["detail"][0]["field"] == "manifest"
    assert "resolves outside the uploaded files" in response.json()["detail"][0]["message"]
    bad_model = upload(api, manifest, files, damper_id="bad id!")
    assert bad_model.status_code == 422 and bad_model.json()["detail"][0]["field"] == "damper_id"
    assert sorted((api.service.data_dir / "identifications").glob("*")) == before
    # a manifest naming a file that was not uploaded: the job fails, its error names no server path
    view = finished(api, upload(api, manifest.replace("u0.txt", "missing.txt"), files, model="viscous"))
    assert view["state"] == "failed" and "missing.txt" in view["error"]
    assert str(api.service.data_dir.resolve()) not in view["error"] and "/tmp" not in view["error"]
    assert f"identifications/{view['id']}/upload/missing.txt" in view["error"]



def test_a_run_id_is_read_from_the_runs_folder_and_a_linked_run_is_not(api, folders) -> None:
    pytest.importorskip("pzdrig.identify.jobs")
    if not (SAMPLE_RUN / "run.json").is_file():
        pytest.skip(f"{SAMPLE_RUN} absent (python -m pzdrig.service.tools.record_sample_logs)")
    _, outside = folders
    runs = api.service.settings.runs_dir
    run_id = "20000101T000000-a1b2c3"
    if not (runs / run_id).is_dir():
        shutil.copytree(SAMPLE_RUN, runs / run_id)
    view = finished(api, api.post("/identifications", role="engineer",
                                  json={"sources": [run_id], "model": "viscous", "seed": 0}))
    assert view["state"] == "completed", view["error"]
    linked = "20000101T000000-11111b"
    (outside / "run").mkdir(exist_ok=True)
    (outside / "run" / "run.json").write_text("{}")
    (runs / linked).unlink(missing_ok=True)
    (runs / linked).symlink_to(outside / "run", target_is_directory=True)
    assert "neither a run id" in refused(api, [linked])
