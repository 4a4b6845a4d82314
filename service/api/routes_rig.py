"""Rig status, e-stop (every role, bypasses the queue) and fault reset."""

from __future__ import annotations

import math
import time
from typing import Any

from fastapi import APIRouter, Depends, Request
from pzdrig.service.api import auth
from pzdrig.service.api.deps import ServiceDep
from pzdrig.service.api.models import EstopRequest
from pzdrig.service.jsonable import jsonable

router = APIRouter(tags=["rig"])


def _finite(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


@router.get("/rig/status")
def rig_status(service: ServiceDep, _: auth.Principal = Depends(auth.viewer)) -> dict[str, Any]:
    """Latest RIG_STATUS (SI), amplifier voltage (the rig's cached poll, with its age), e-stop latch,
    active run, CAN link health, recent faults. No serial or CAN I/O."""
    engine = service.engine
    status: dict[str, Any] = {}
    try:
        status = {k: _finite(v) for k, v in jsonable(service.rig.status()).items()}
    except Exception as exc:  # noqa: BLE001 - a status read failing for any reason is shown, not a 500
        status = {"error": f"{type(exc).__name__}: {exc}"}
    rig = service.rig
    voltage = _finite(rig.last_measured_voltage_v)
    voltage_age = _finite(rig.last_measured_voltage_age_s)
    faults = [jsonable(f) for f in list(service.rig.faults)[-20:]]
    last = engine.last_sample_host_s
    link_health = {k: _finite(v) for k, v in rig.link_health().items()}
    return {"rig": status, "measured_voltage_v": voltage, "measured_voltage_age_s": voltage_age,
            "estop_latched": engine.estop_latched,
            "estop_reason": engine.estop_reason, "active_run_id": engine.active_run_id,
            "queued_runs": engine.queued_run_ids(), "simulated": service.sim is not None,
            "last_sample_age_s": None if last is None else time.monotonic() - last,
            "heartbeat_max_interval_s": link_health["heartbeat_max_interval_s"], "can_link": link_health,
            "faults": [{k: _finite(v) for k, v in f.items()} for f in faults]}


@router.post("/rig/estop", status_code=202)
def estop(request: Request, service: ServiceDep, body: EstopRequest | None = None,
          principal: auth.Principal = Depends(auth.estop_any_role)) -> dict[str, Any]:
    """Emergency stop: sent to the rig at once from this request thread, bypassing the run queue."""
    reason = f"{(body or EstopRequest()).reason} (by {principal.name})"
    run_id = service.engine.estop(reason)
    request.state.audit_detail = reason
    return {"estop": True, "reason": reason, "aborted_run_id": run_id}


@router.post("/rig/reset")
def reset(service: ServiceDep, _: auth.Principal = Depends(auth.operator)) -> dict[str, Any]:
    """Clear the e-stop latch and latched rig faults (queued runs may then start)."""
    engine = service.engine
    engine.reset()
    return {"estop_latched": engine.estop_latched}
